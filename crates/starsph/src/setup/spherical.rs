//! Random spheres with analytic gravitational potentials, for testing and benchmarking gravity.
//!
//! Radii are drawn by inverting the enclosed-mass fraction M(<r)/M at a uniform deviate, directions
//! uniformly on the sphere; masses are equal.
//!
//! - [`uniform_sphere`]: constant density inside R; M(<r)/M = (r/R)³, and
//!   φ = −GM(3R² − r²)/(2R³) inside, −GM/r outside ([`uniform_sphere_potential`]).
//! - [`polytrope_n1`]: the n = 1 polytrope with M = R = 1 (G = 1): ρ = (π/4) sin(πr)/(πr)
//!   (Lane–Emden θ = sin ξ/ξ, ξ = πr; Chandrasekhar 1939, ch. IV), M(<r) = (sin πr − πr cos πr)/π.
//!   Its potential follows from hydrostatic equilibrium: for P = Kρ², dP/ρ = 2K dρ, so
//!   φ + 2Kρ is constant; with K = 2/π and φ(1) = −GM/R = −1, φ(r) = −1 − sin(πr)/(πr) inside
//!   ([`polytrope_n1_potential`]; dφ/dr = M(<r)/r² checks it), −1/r outside.

use super::check_particle_count;
use super::random::Xoshiro256PlusPlus;
use crate::error::{Error, Result};
use crate::math::Vec3;
use crate::particles::Particles;
use std::f64::consts::PI;

fn check_n(n: usize) -> Result<()> {
    if n == 0 {
        return Err(Error::InvalidParameter {
            name: "particles".into(),
            message: "need at least one particle".into(),
        });
    }
    check_particle_count(n, "particles")
}

fn direction(rng: &mut Xoshiro256PlusPlus, r: f64) -> Vec3 {
    let cos_t = 2.0 * rng.uniform_f64() - 1.0;
    let sin_t = (1.0 - cos_t * cos_t).max(0.0).sqrt();
    let phi = 2.0 * PI * rng.uniform_f64();
    [r * sin_t * phi.cos(), r * sin_t * phi.sin(), r * cos_t]
}

/// `n` equal-mass particles of total mass `total_mass`, uniformly at random in the sphere of
/// radius `radius` centred on the origin (every other field zeroed).
///
/// Errors: `n == 0`; `radius` or `total_mass` not finite and > 0.
pub fn uniform_sphere(n: usize, radius: f64, total_mass: f64, seed: u64) -> Result<Particles> {
    check_n(n)?;
    for (name, v) in [("radius", radius), ("mass", total_mass)] {
        if !(v.is_finite() && v > 0.0) {
            return Err(Error::InvalidParameter {
                name: name.into(),
                message: format!("must be a finite number > 0, got {v}"),
            });
        }
    }
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let mut p = Particles::zeroed(n);
    for pos in p.position.iter_mut() {
        let r = radius * rng.uniform_f64().cbrt();
        *pos = direction(&mut rng, r);
    }
    p.mass.fill(total_mass / n as f64);
    Ok(p)
}

/// φ(r) of a uniform sphere of mass `total_mass` and radius `radius`: −GM(3R² − r²)/(2R³) inside,
/// −GM/r outside.
pub fn uniform_sphere_potential(
    r: f64,
    radius: f64,
    total_mass: f64,
    gravitational_constant: f64,
) -> f64 {
    let gm = gravitational_constant * total_mass;
    if r < radius {
        -gm * (3.0 * radius * radius - r * r) / (2.0 * radius * radius * radius)
    } else {
        -gm / r
    }
}

/// Enclosed mass of the n = 1 polytrope with M = R = 1: (sin πr − πr cos πr)/π for r ≤ 1, 1 beyond.
pub fn polytrope_n1_mass(r: f64) -> f64 {
    if r >= 1.0 {
        1.0
    } else {
        let x = PI * r;
        (x.sin() - x * x.cos()) / PI
    }
}

/// Density of the n = 1 polytrope with M = R = 1: (π/4) sin(πr)/(πr) for r < 1 (π/4 at r = 0), 0
/// beyond.
pub fn polytrope_n1_density(r: f64) -> f64 {
    if r >= 1.0 {
        0.0
    } else if r == 0.0 {
        PI / 4.0
    } else {
        let x = PI * r;
        0.25 * PI * x.sin() / x
    }
}

/// Potential of the n = 1 polytrope with M = R = G = 1: −1 − sin(πr)/(πr) inside (−2 at the centre),
/// −1/r outside.
pub fn polytrope_n1_potential(r: f64) -> f64 {
    if r >= 1.0 {
        -1.0 / r
    } else if r == 0.0 {
        -2.0
    } else {
        let x = PI * r;
        -1.0 - x.sin() / x
    }
}

/// `n` equal-mass particles (total mass 1) sampling the n = 1 polytrope with M = R = 1, centred on
/// the origin: r solves M(<r) = X for a uniform deviate X (bisection to round-off; M is monotonic
/// on [0, 1]).
///
/// Errors: `n == 0`.
pub fn polytrope_n1(n: usize, seed: u64) -> Result<Particles> {
    check_n(n)?;
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let mut p = Particles::zeroed(n);
    for pos in p.position.iter_mut() {
        let target = rng.uniform_f64();
        let (mut lo, mut hi) = (0.0f64, 1.0f64);
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if polytrope_n1_mass(mid) < target {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        *pos = direction(&mut rng, 0.5 * (lo + hi));
    }
    p.mass.fill(1.0 / n as f64);
    Ok(p)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::norm;

    #[test]
    fn polytrope_profile_is_consistent() {
        // dM/dr = 4π r² ρ and dφ/dr = M/r² by central differences.
        for i in 1..100 {
            let r = 0.01 * i as f64;
            let d = 1e-6;
            let dm = (polytrope_n1_mass(r + d) - polytrope_n1_mass(r - d)) / (2.0 * d);
            assert!(
                (dm - 4.0 * PI * r * r * polytrope_n1_density(r)).abs() < 1e-7,
                "r = {r}"
            );
            let dphi = (polytrope_n1_potential(r + d) - polytrope_n1_potential(r - d)) / (2.0 * d);
            assert!(
                (dphi - polytrope_n1_mass(r) / (r * r)).abs() < 1e-6,
                "r = {r}"
            );
        }
        assert!((polytrope_n1_mass(1.0 - 1e-12) - 1.0).abs() < 1e-9);
        assert!((polytrope_n1_potential(1.0 - 1e-9) + 1.0).abs() < 1e-8);
    }

    #[test]
    fn samples_follow_the_mass_profile() {
        let n = 20_000;
        let p = polytrope_n1(n, 3).unwrap();
        let inside = p.position.iter().filter(|q| norm(q) < 0.5).count() as f64 / n as f64;
        // Binomial standard deviation √(p(1−p)/n) ≈ 0.0035.
        assert!((inside - polytrope_n1_mass(0.5)).abs() < 0.015, "{inside}");
        let s = uniform_sphere(n, 2.0, 3.0, 4).unwrap();
        let inside = s.position.iter().filter(|q| norm(q) < 1.0).count() as f64 / n as f64;
        assert!((inside - 0.125).abs() < 0.01, "{inside}");
        assert!((s.mass.iter().sum::<f64>() - 3.0).abs() < 1e-9);
        assert!(
            uniform_sphere(0, 1.0, 1.0, 1).is_err() && uniform_sphere(5, -1.0, 1.0, 1).is_err()
        );
    }
}
