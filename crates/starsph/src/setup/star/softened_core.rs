//! A softened core: the centre of a profile replaced by a point mass and a smooth gas core in
//! hydrostatic equilibrium with it (Lau et al. 2022, MNRAS 512, 5435, §2; the method of Phantom's
//! `set_softened_core` with a cubic core).
//!
//! ## Method
//! Inside the core radius r_c the gas density becomes the cubic
//!
//! ρ(r) = d + b r² + a r³,
//!
//! whose derivative is zero at the centre, and whose value and slope at r_c match those of the
//! profile there (ρ_h = ρ(r_c), ρ′_h = the slope of the table's interval holding r_c). The
//! point mass has mass M_c and the M4 kernel's softening with h = ε = r_c/2, so that its
//! force is Newtonian from r_c on (support 2ε); its field inside is
//! g_core(r) = G M_c m(<r/ε)/r² ([`crate::gravity::softening`]). The gas mass inside r_c is
//! m_soft = m(r_c) − M_c, so that the mass inside r_c, core and gas together, is that of the profile.
//! The three conditions give
//!
//! a = 15 m_soft / (2π r_c⁶) − 10 ρ_h / r_c³ + 2 ρ′_h / r_c²,   b = ρ′_h / (2 r_c) − 3 a r_c / 2,
//! d = ρ_h − a r_c³ − b r_c²,
//!
//! and the gas mass inside r is m_gas(r) = 4π (d r³/3 + b r⁵/5 + a r⁶/6).
//!
//! **The choice of M_c and r_c.** The cubic decreases monotonically on (0, r_c] when b ≤ 0 (its
//! derivative is r (3 a r + 2 b), and 3 a r_c + 2 b = ρ′_h / r_c ≤ 0 where the profile
//! decreases), that is when m_soft ≥ 4π (ρ_h r_c³/3 − ρ′_h r_c⁴/18); it is then ≥ ρ_h > 0. So:
//! - given `core_radius` r_c, the core takes the largest mass that keeps the gas monotonic:
//!   M_c = m(r_c) − 4π (ρ_h r_c³/3 − ρ′_h r_c⁴/18), i.e. b = 0 and ρ = d + a r³, flat to second
//!   order at the centre;
//! - given `core_mass` M_c, the core radius is the smallest r_c at which that mass keeps the gas
//!   monotonic: the first r (table intervals from the centre out, bisected within an interval)
//!   where m(r) − 4π (ρ r³/3 − ρ′ r⁴/18) reaches M_c.
//!
//! Phantom instead steps M_c (or r_c) until the cubic is monotonic and nowhere above 1.3 times
//! the original density; ours is the closed-form end of the same family: the densest point mass,
//! or the smallest softening, for which the gas density still decreases outwards. (Taking
//! r_c = r(m = M_c) would leave no gas inside r_c: the cubic would have to reach zero density.)
//!
//! **Pressure.** From P(r_c) (the profile's) inwards, dP/dr = −ρ (G m_gas(r)/r² + g_core(r)),
//! integrated by 5-point Gauss–Legendre quadrature over each of [`SOFTENED_ROWS`] equal
//! intervals of [0, r_c] (one row falls on r = ε, where the kernel's pieces join). Outside r_c the
//! profile is unchanged: the same ρ and P rows, m_gas = m − M_c. G = 1, the profile's code units.

use super::profile::{check_positive, interval, StellarProfile};
use crate::error::{Error, Result};
use crate::gravity::Softening;
use crate::kernel::M4;
use crate::point_mass::PointMasses;
use std::f64::consts::PI;

/// Equal intervals of the softened table inside r_c (even, so that ε = r_c/2 is a row).
pub const SOFTENED_ROWS: usize = 2000;

/// The least core mass, as a share of m(r_c), that a given `core_radius` must leave room for.
pub const MIN_CORE_SHARE: f64 = 1e-9;

/// How the size of the core is given.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CoreSize {
    /// The point mass M_c (`core_mass`); r_c follows (module docs).
    Mass(f64),
    /// The core radius r_c = 2ε (`core_radius`); M_c follows (module docs).
    Radius(f64),
}

/// The point mass of a softened core.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PointCore {
    /// The point mass M_c.
    pub mass: f64,
    /// The core radius r_c, inside which the profile was replaced.
    pub radius: f64,
    /// The softening length ε = r_c/2 of the point mass (M4 kernel, support 2ε).
    pub softening: f64,
}

/// A profile with a softened core: the gas profile and the point mass (module docs).
#[derive(Clone, Debug, PartialEq)]
pub struct SoftenedCore {
    /// The gas: ρ, P and the gas mass m_gas(r) (the point mass excluded), from 0 to R.
    pub gas: StellarProfile,
    /// The point mass.
    pub core: PointCore,
}

/// The softened field of a point mass `mass` with softening length `softening` at radius `r`
/// (G = 1): m(<r/ε)/r² for the M4 kernel, Newtonian for r ≥ 2ε.
pub fn core_gravity(r: f64, mass: f64, softening: f64) -> f64 {
    mass * M4.radial_force(r, softening)
}

/// The cubic density of the softened gas and its enclosed mass.
#[derive(Clone, Copy, Debug)]
struct Cubic {
    a: f64,
    b: f64,
    d: f64,
}

impl Cubic {
    fn density(&self, r: f64) -> f64 {
        self.d + r * r * (self.b + self.a * r)
    }

    fn mass(&self, r: f64) -> f64 {
        4.0 * PI * r.powi(3) * (self.d / 3.0 + r * r * (self.b / 5.0 + self.a * r / 6.0))
    }
}

/// The least gas mass inside `r` that keeps the cubic monotonic (b = 0), for the profile's ρ and
/// slope `slope` at r.
fn least_soft_mass(rho: f64, slope: f64, r: f64) -> f64 {
    4.0 * PI * (rho * r.powi(3) / 3.0 - slope * r.powi(4) / 18.0)
}

/// The slope of the table's density on interval `i`.
fn slope_of(profile: &StellarProfile, i: usize) -> f64 {
    let (r, rho) = (profile.radii(), profile.densities());
    (rho[i + 1] - rho[i]) / (r[i + 1] - r[i])
}

/// 5-point Gauss–Legendre nodes and weights on [−1, 1].
const GAUSS5: [(f64, f64); 5] = [
    (-0.906_179_845_938_664, 0.236_926_885_056_189_1),
    (-0.538_469_310_105_683_1, 0.478_628_670_499_366_5),
    (0.0, 0.568_888_888_888_888_9),
    (0.538_469_310_105_683_1, 0.478_628_670_499_366_5),
    (0.906_179_845_938_664, 0.236_926_885_056_189_1),
];

/// Replaces the core of `profile` by a point mass and a softened gas core (module docs).
///
/// # Errors
/// [`Error::InvalidParameter`] naming `core_radius` (not finite and > 0, not inside the star, the
/// density rising outwards at r_c, or too little mass inside r_c for a core) or `core_mass` (not
/// finite and > 0, not below the star's mass, or no core radius at which it keeps the gas
/// monotonic).
pub fn soften_core(profile: &StellarProfile, size: CoreSize) -> Result<SoftenedCore> {
    let bad = |name: &str, message: String| Error::InvalidParameter {
        name: name.into(),
        message,
    };
    let (radius, mass) = (profile.radius(), profile.total_mass());
    let (rc, slope, mc) = match size {
        CoreSize::Radius(rc) => {
            check_positive("core_radius", rc)?;
            if rc >= radius || profile.density(rc) <= 0.0 {
                return Err(bad(
                    "core_radius",
                    format!("r_c = {rc} must lie inside the star (R = {radius}, ρ > 0)"),
                ));
            }
            let slope = slope_of(profile, interval(profile.radii(), rc));
            if slope > 0.0 {
                return Err(bad(
                    "core_radius",
                    format!("the density increases outwards at r_c = {rc} (dρ/dr = {slope}); a softened core needs it to decrease"),
                ));
            }
            let (m_h, rho_h) = (profile.enclosed_mass(rc), profile.density(rc));
            let mc = m_h - least_soft_mass(rho_h, slope, rc);
            if !(mc > MIN_CORE_SHARE * m_h) {
                return Err(bad(
                    "core_radius",
                    format!("r_c = {rc}: the profile holds m(r_c) = {m_h} inside r_c, no more than a monotonic gas core of that radius needs ({}); choose a larger core radius", m_h - mc),
                ));
            }
            (rc, slope, mc)
        }
        CoreSize::Mass(mc) => {
            check_positive("core_mass", mc)?;
            if mc >= mass {
                return Err(bad(
                    "core_mass",
                    format!("M_c = {mc} must be below the star's mass {mass}"),
                ));
            }
            let (rc, slope) = core_radius_for_mass(profile, mc).ok_or_else(|| {
                bad(
                    "core_mass",
                    format!("M_c = {mc}: no core radius inside the star leaves a monotonic gas density about a point mass of this mass"),
                )
            })?;
            (rc, slope, mc)
        }
    };
    build(profile, rc, slope, mc)
}

/// The smallest r at which the largest monotonic core mass reaches `mc`, and the slope of the
/// interval it lies in (module docs); `None` when no r below the surface does.
fn core_radius_for_mass(profile: &StellarProfile, mc: f64) -> Option<(f64, f64)> {
    let r = profile.radii();
    let reach = |x: f64, slope: f64| {
        profile.enclosed_mass(x) - least_soft_mass(profile.density(x), slope, x) - mc
    };
    for i in 0..r.len() - 1 {
        let slope = slope_of(profile, i);
        if slope > 0.0 {
            continue;
        }
        let (lo, hi) = (r[i], r[i + 1]);
        if lo > 0.0 && reach(lo, slope) >= 0.0 {
            return Some((lo, slope));
        }
        // The end of the interval, approached from inside (the slope of this interval).
        let end = if profile.densities()[i + 1] > 0.0 {
            hi
        } else {
            // Stop short of the surface, where ρ = 0.
            lo + (hi - lo) * (1.0 - 1e-9)
        };
        if reach(end, slope) >= 0.0 {
            let (mut a, mut b) = (lo, end);
            for _ in 0..200 {
                let mid = 0.5 * (a + b);
                if mid <= a || mid >= b {
                    break;
                }
                if reach(mid, slope) >= 0.0 {
                    b = mid;
                } else {
                    a = mid;
                }
            }
            return Some((b, slope));
        }
    }
    None
}

/// The softened profile for core radius `rc`, slope `slope` of the profile's density at r_c and
/// core mass `mc`.
fn build(profile: &StellarProfile, rc: f64, slope: f64, mc: f64) -> Result<SoftenedCore> {
    let (rho_h, m_h, p_h) = (
        profile.density(rc),
        profile.enclosed_mass(rc),
        profile.pressure(rc),
    );
    let m_soft = m_h - mc;
    let a = 7.5 * m_soft / (PI * rc.powi(6)) - 10.0 * rho_h / rc.powi(3) + 2.0 * slope / (rc * rc);
    // b ≤ 0 (monotonic) by the choice of M_c; the clamp removes a rounding error's sign.
    let b = (0.5 * slope / rc - 1.5 * a * rc).min(0.0);
    let d = rho_h - a * rc.powi(3) - b * rc * rc;
    let cubic = Cubic { a, b, d };
    let eps = 0.5 * rc;
    let n = SOFTENED_ROWS;
    let mut r: Vec<f64> = (0..=n).map(|j| rc * (j as f64 / n as f64)).collect();
    r[n] = rc;
    let mut rho: Vec<f64> = r.iter().map(|&x| cubic.density(x)).collect();
    rho[n] = rho_h;
    let mut m: Vec<f64> = r.iter().map(|&x| cubic.mass(x)).collect();
    m[0] = 0.0;
    m[n] = m_soft;
    for j in 1..n {
        m[j] = m[j].max(m[j - 1]);
    }
    for j in (0..n).rev() {
        m[j] = m[j].min(m[j + 1]);
    }
    // dP/dr = −ρ (m_gas/r² + g_core), from P(r_c) inwards.
    let integrand =
        |x: f64| cubic.density(x) * (cubic.mass(x) / (x * x) + core_gravity(x, mc, eps));
    let mut p = vec![0.0; n + 1];
    p[n] = p_h;
    for j in (1..=n).rev() {
        let (lo, hi) = (r[j - 1], r[j]);
        let (mid, half) = (0.5 * (lo + hi), 0.5 * (hi - lo));
        let integral: f64 = GAUSS5
            .iter()
            .map(|&(x, w)| w * integrand(mid + half * x))
            .sum::<f64>()
            * half;
        p[j - 1] = p[j] + integral;
    }
    // Outside r_c: the profile's rows, the point mass taken out of m.
    let (r0, rho0, p0, m0) = (
        profile.radii(),
        profile.densities(),
        profile.pressures(),
        profile.masses(),
    );
    for k in 0..r0.len() {
        if r0[k] > rc {
            r.push(r0[k]);
            rho.push(rho0[k]);
            p.push(p0[k]);
            let last = m[m.len() - 1];
            m.push((m0[k] - mc).max(last));
        }
    }
    let gas = StellarProfile::from_columns(r, rho, p, Some(m))?;
    Ok(SoftenedCore {
        gas,
        core: PointCore {
            mass: mc,
            radius: rc,
            softening: eps,
        },
    })
}

impl PointCore {
    /// The point mass at the origin, at rest, with mass M_c, softening ε and star tag `star_id`.
    pub fn point_masses(&self, star_id: i32) -> PointMasses {
        let mut pm = PointMasses::new();
        pm.push([0.0; 3], [0.0; 3], self.mass, self.softening);
        pm.star[0] = star_id;
        pm
    }
}

#[cfg(test)]
mod tests {
    use super::super::composite::CompositePolytrope;
    use super::*;

    fn giant() -> StellarProfile {
        CompositePolytrope::giant().profile().unwrap()
    }

    /// The checks of the brief: equilibrium with the softened core, mass, a positive monotonic
    /// density, and the profile unchanged outside r_c.
    fn check(original: &StellarProfile, core: &SoftenedCore) {
        let gas = &core.gas;
        let (mc, rc, eps) = (core.core.mass, core.core.radius, core.core.softening);
        assert_eq!(eps, 0.5 * rc);
        // Mass: M_c + gas = M.
        let total = mc + gas.total_mass();
        assert!(
            (total / original.total_mass() - 1.0).abs() < 1e-10,
            "{total} vs {}",
            original.total_mass()
        );
        // Inside r_c: positive, monotonic, in equilibrium (three-point derivative, uniform grid).
        let (r, pr, rho, m) = (gas.radii(), gas.pressures(), gas.densities(), gas.masses());
        let inner = r.iter().position(|&x| x == rc).unwrap();
        assert_eq!(inner, SOFTENED_ROWS);
        assert!(((m[inner] + mc) / original.enclosed_mass(rc) - 1.0).abs() < 1e-12);
        let dr = r[1] - r[0];
        let mut scale = 0.0f64;
        let mut worst = 0.0f64;
        for j in 0..=inner {
            assert!(rho[j] > 0.0, "ρ[{j}] = {}", rho[j]);
            if j > 0 {
                assert!(rho[j] <= rho[j - 1], "ρ rises at row {j}");
                assert!(pr[j] < pr[j - 1], "P rises at row {j}");
            }
            if j > 0 && j < inner {
                let dpdr = (pr[j + 1] - pr[j - 1]) / (2.0 * dr);
                let g = m[j] / (r[j] * r[j]) + core_gravity(r[j], mc, eps);
                scale = scale.max(rho[j] * g);
                worst = worst.max((dpdr + rho[j] * g).abs());
            }
        }
        // The central difference's error is Δr²/6 |P‴|, about (Δr/r_c)² of ρg.
        let tolerance = 10.0 * (dr / rc).powi(2) * scale;
        assert!(
            worst < tolerance,
            "|dP/dr + ρg| = {worst:e}, allowed {tolerance:e}"
        );
        // The gas's own equilibrium uses m_gas: the total enclosed mass at r_c is the original's.
        // Outside r_c: unchanged.
        let r0 = original.radii();
        for (k, &x) in r0.iter().enumerate() {
            if x <= rc {
                continue;
            }
            for y in [x, 0.5 * (x + r0[(k + 1).min(r0.len() - 1)])] {
                assert_eq!(gas.density(y), original.density(y), "ρ at {y}");
                assert_eq!(gas.pressure(y), original.pressure(y), "P at {y}");
                let (a, b) = (gas.enclosed_mass(y) + mc, original.enclosed_mass(y));
                assert!((a / b - 1.0).abs() < 1e-12, "m at {y}: {a} vs {b}");
            }
        }
        // Just outside r_c too (inside the table interval that holds it).
        let y = rc * (1.0 + 1e-6);
        assert!((gas.density(y) / original.density(y) - 1.0).abs() < 1e-12);
        assert!((gas.pressure(y) / original.pressure(y) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn core_radius_gives_a_core_in_equilibrium_with_the_gas() {
        let original = giant();
        for rc in [2.0, 3.0, 6.0] {
            let core = soften_core(&original, CoreSize::Radius(rc)).unwrap();
            assert_eq!(core.core.radius, rc);
            assert!(core.core.mass > 0.0 && core.core.mass < original.enclosed_mass(rc));
            check(&original, &core);
        }
    }

    #[test]
    fn core_mass_gives_the_smallest_radius_that_keeps_the_gas_monotonic() {
        let original = giant();
        for mc in [0.1, 0.3, 0.35] {
            let core = soften_core(&original, CoreSize::Mass(mc)).unwrap();
            assert_eq!(core.core.mass, mc);
            assert!(original.enclosed_mass(core.core.radius) > mc);
            check(&original, &core);
            // A slightly smaller radius with the same M_c would need a rising density.
            let smaller =
                soften_core(&original, CoreSize::Radius(core.core.radius * 0.99)).unwrap();
            assert!(smaller.core.mass < mc, "{} vs {mc}", smaller.core.mass);
        }
        // A polytrope works the same way.
        let n3 = StellarProfile::polytrope(3.0, 1.0, 1.0).unwrap();
        check(&n3, &soften_core(&n3, CoreSize::Mass(0.2)).unwrap());
        check(&n3, &soften_core(&n3, CoreSize::Radius(0.1)).unwrap());
    }

    #[test]
    fn bad_core_sizes_name_the_key() {
        let original = giant();
        let cases = [
            (CoreSize::Radius(-1.0), "core_radius"),
            (CoreSize::Radius(f64::NAN), "core_radius"),
            (CoreSize::Radius(30.0), "core_radius"),
            (CoreSize::Radius(100.0), "core_radius"),
            (CoreSize::Mass(0.0), "core_mass"),
            (CoreSize::Mass(1.5), "core_mass"),
            (CoreSize::Mass(f64::INFINITY), "core_mass"),
        ];
        for (size, key) in cases {
            match soften_core(&original, size) {
                Err(Error::InvalidParameter { name, .. }) => assert_eq!(name, key, "{size:?}"),
                other => panic!("{size:?}: {other:?}"),
            }
        }
        // A uniform-density star holds too little mass inside any r_c for a point mass.
        let flat = StellarProfile::from_columns(
            vec![0.0, 0.5, 1.0],
            vec![1.0, 1.0, 1.0],
            vec![1.0, 0.5, 0.0],
            None,
        )
        .unwrap();
        assert!(matches!(
            soften_core(&flat, CoreSize::Radius(0.5)),
            Err(Error::InvalidParameter { name, .. }) if name == "core_radius"
        ));
    }
}
