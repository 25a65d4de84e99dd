//! Strongly clustered particle sets, for testing and benchmarking the neighbour search where the
//! smoothing length varies by orders of magnitude.
//!
//! - [`plummer`]: the Plummer (1911, MNRAS 71, 460) sphere, ρ(r) = 3M/(4πa³) (1 + r²/a²)^{-5/2},
//!   sampled by inverting its cumulative mass M(<r)/M = r³/(r² + a²)^{3/2} (Aarseth, Hénon &
//!   Wielen 1974, A&A 37, 183, eq. A2), truncated at `cutoff · a`. With 10⁶ particles and a cutoff
//!   of 100 a, h spans more than three decades. Each particle gets the specific internal energy
//!   of a γ = 5/3 gas in hydrostatic equilibrium in the sphere's own gravity (G = 1): the isotropic
//!   velocity dispersion of the Plummer model is σ²(r) = GM / (6 √(r² + a²)) (Dejonghe 1987,
//!   MNRAS 224, 13; Binney & Tremaine 2008, §4.3), so P = ρσ² and u = P / ((γ − 1)ρ) =
//!   GM / (4 √(r² + a²)).
//! - [`clumps`]: a mixture in a box: a uniform background (40 %), eight tight Gaussian clumps
//!   (30 %, σ = 2·10⁻⁴ of the box), a thin sheet (20 %, thickness 10⁻⁴ of the box), and pairs of
//!   exactly coincident particles (10 %).

use super::random::Xoshiro256PlusPlus;
use super::{check_particle_count, validate_box};
use crate::error::{Error, Result};
use crate::math::norm2;
use crate::math::Aabb;
use crate::particles::Particles;

/// A Plummer sphere of `n` equal-mass particles, total mass `total_mass`, scale radius `a`,
/// centred on the origin and truncated at radius `cutoff · a` (the mass beyond is left out and the
/// masses still sum to `total_mass`), with the hydrostatic γ = 5/3 internal energy
/// u = G M / (4 √(r² + a²)) (G = 1; see the module docs).
///
/// Errors: `n == 0`, a non-positive or non-finite `a`, `cutoff` or `total_mass` (naming it).
pub fn plummer(n: usize, a: f64, cutoff: f64, total_mass: f64, seed: u64) -> Result<Particles> {
    if n == 0 {
        return Err(Error::InvalidParameter {
            name: "particles".into(),
            message: "need at least one particle".into(),
        });
    }
    check_particle_count(n, "particles")?;
    for (name, v) in [
        ("scale_radius", a),
        ("cutoff", cutoff),
        ("mass", total_mass),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(Error::InvalidParameter {
                name: name.into(),
                message: format!("must be a finite number > 0, got {v}"),
            });
        }
    }
    // Largest enclosed-mass fraction kept: M(<cutoff·a)/M.
    let x_max = cutoff.powi(3) / (cutoff * cutoff + 1.0).powf(1.5);
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let mut p = Particles::zeroed(n);
    for pos in p.position.iter_mut() {
        // Enclosed-mass fraction X in (0, x_max]; r = a (X^{-2/3} − 1)^{-1/2}.
        let x = (1.0 - rng.uniform_f64()) * x_max;
        let r = a / (x.powf(-2.0 / 3.0) - 1.0).max(f64::MIN_POSITIVE).sqrt();
        let cos_t = 2.0 * rng.uniform_f64() - 1.0;
        let sin_t = (1.0 - cos_t * cos_t).max(0.0).sqrt();
        let phi = 2.0 * std::f64::consts::PI * rng.uniform_f64();
        *pos = [r * sin_t * phi.cos(), r * sin_t * phi.sin(), r * cos_t];
    }
    for (u, q) in p.internal_energy.iter_mut().zip(&p.position) {
        *u = total_mass / (4.0 * (norm2(q) + a * a).sqrt());
    }
    p.mass.fill(total_mass / n as f64);
    Ok(p)
}

/// A standard normal deviate (Box–Muller).
fn gaussian(rng: &mut Xoshiro256PlusPlus) -> f64 {
    let u1 = 1.0 - rng.uniform_f64();
    let u2 = rng.uniform_f64();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

/// The clustered mixture described in the module docs, `n` equal-mass particles in `bounds`
/// (clump points falling outside the box are kept: the box only sets the scales), total mass =
/// box volume.
///
/// Errors: `n == 0` or a bad box.
pub fn clumps(n: usize, bounds: Aabb, seed: u64) -> Result<Particles> {
    if n == 0 {
        return Err(Error::InvalidParameter {
            name: "particles".into(),
            message: "need at least one particle".into(),
        });
    }
    check_particle_count(n, "particles")?;
    let e = validate_box(&bounds)?;
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let unit =
        |rng: &mut Xoshiro256PlusPlus| [rng.uniform_f64(), rng.uniform_f64(), rng.uniform_f64()];
    let centres: Vec<[f64; 3]> = (0..8)
        .map(|_| unit(&mut rng).map(|c| 0.1 + 0.8 * c))
        .collect();
    let mut p = Particles::zeroed(n);
    let (mut i, mut draw) = (0, 0usize);
    while i < n {
        let u = [rng.uniform_f64(), rng.uniform_f64(), rng.uniform_f64()];
        let kind = draw % 10;
        draw += 1;
        let q = match kind {
            0..=3 => u,
            4..=6 => {
                let c = centres[(draw / 10) % 8];
                [
                    c[0] + 2e-4 * gaussian(&mut rng),
                    c[1] + 2e-4 * gaussian(&mut rng),
                    c[2] + 2e-4 * gaussian(&mut rng),
                ]
            }
            7 | 8 => [u[0], 0.5 + 1e-4 * (u[1] - 0.5), u[2]],
            _ => u,
        };
        let pos = [
            bounds.lo[0] + q[0] * e[0],
            bounds.lo[1] + q[1] * e[1],
            bounds.lo[2] + q[2] * e[2],
        ];
        p.position[i] = pos;
        i += 1;
        if kind == 9 && i < n {
            // Its exact twin: coincident particles.
            p.position[i] = pos;
            i += 1;
        }
    }
    p.mass.fill(e[0] * e[1] * e[2] / n as f64);
    Ok(p)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::norm;

    #[test]
    fn plummer_half_mass_radius() {
        // M(<r)/M = 1/2 at r = a / sqrt(2^{2/3} − 1) ≈ 1.3048 a (untruncated). With cutoff 1000 a the
        // truncation moves it by < 1e-6; the sampling error of the median of 20000 points is
        // ≈ 1/(2 f(r½) √N) in r, about 0.01 a, so 5σ is 0.05 a.
        let n = 20_000;
        let p = plummer(n, 1.0, 1000.0, 1.0, 3).unwrap();
        let mut r: Vec<f64> = p.position.iter().map(norm).collect();
        r.sort_by(f64::total_cmp);
        let want = 1.0 / (2f64.powf(2.0 / 3.0) - 1.0).sqrt();
        assert!((r[n / 2] - want).abs() < 0.05, "{} vs {want}", r[n / 2]);
        assert!(r[n - 1] <= 1000.0 * (1.0 + 1e-12));
        assert!((p.mass.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        // u = M/(4√(r²+a²)): M/(4a) at the centre, falling as 1/(4r) far out.
        let i = (0..n)
            .min_by(|&i, &j| r_of(&p, i).total_cmp(&r_of(&p, j)))
            .unwrap();
        assert!((p.internal_energy[i] - 0.25 / (r_of(&p, i).powi(2) + 1.0).sqrt()).abs() < 1e-15);
        assert!(p.internal_energy.iter().all(|&u| u > 0.0 && u <= 0.25));
    }

    fn r_of(p: &Particles, i: usize) -> f64 {
        let q = p.position[i];
        norm(&q)
    }

    #[test]
    fn clumps_mix_has_coincident_pairs_and_is_deterministic() {
        let b = Aabb {
            lo: [0.0; 3],
            hi: [1.0; 3],
        };
        let p = clumps(1000, b, 2).unwrap();
        assert_eq!(p, clumps(1000, b, 2).unwrap());
        let twins = (1..p.len())
            .filter(|&i| p.position[i] == p.position[i - 1])
            .count();
        // One draw in ten (draws 9, 19, …) makes a twin pair: 1000 particles take 910 draws, and the
        // last one (draw 909) has no room left for its twin, so 90 pairs.
        assert_eq!(twins, 90);
        assert!(clumps(0, b, 2).is_err());
        assert!(plummer(10, -1.0, 10.0, 1.0, 1).is_err());
    }
}
