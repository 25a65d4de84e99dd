//! Uniform random (Poisson) particle distributions and the deterministic generator behind them.
//!
//! The generator is xoshiro256++ (Blackman & Vigna 2018, "Scrambled linear pseudorandom number
//! generators", arXiv:1805.01407; ACM TOMS 47, 36, 2021), whose 256-bit state is filled from a
//! 64-bit seed by SplitMix64 (Steele, Lea & Flood 2014, OOPSLA; the seeding the authors recommend).
//! It is small, fast and the same on every platform, so a seed names one particle set for ever.
//!
//! A uniform random box of `n` points at number density n = N/V is the Poisson test problem of
//! `docs/VALIDATION.md`: with fixed h the mean summed density is ρ (1 + 32/(3 N_N)) and its
//! relative scatter 2.039/√N_N.

use super::{check_particle_count, validate_box};
use crate::error::{Error, Result};
use crate::math::Aabb;
use crate::particles::Particles;

/// SplitMix64 step: advances `state` and returns the next output.
#[inline]
fn splitmix64(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The xoshiro256++ pseudorandom generator (Blackman & Vigna 2018), seeded by SplitMix64.
///
/// Not cryptographic; meant for reproducible initial conditions. The same seed gives the same
/// sequence on every platform and in every build.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Xoshiro256PlusPlus {
    s: [u64; 4],
}

impl Xoshiro256PlusPlus {
    /// A generator whose state is four successive SplitMix64 outputs from `seed`
    /// (never the all-zero state, for which xoshiro would be stuck).
    pub fn seed_from_u64(seed: u64) -> Self {
        let mut sm = seed;
        let s = [
            splitmix64(&mut sm),
            splitmix64(&mut sm),
            splitmix64(&mut sm),
            splitmix64(&mut sm),
        ];
        // SplitMix64 is a bijection of its counter, so four zero outputs in a row cannot occur.
        Xoshiro256PlusPlus { s }
    }

    /// The next 64 random bits.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        let s = &mut self.s;
        let result = s[0].wrapping_add(s[3]).rotate_left(23).wrapping_add(s[0]);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        result
    }

    /// A uniform deviate in [0, 1): the top 53 bits of [`next_u64`](Self::next_u64) times 2⁻⁵³,
    /// so every value is a multiple of 2⁻⁵³ and 1 is never returned.
    #[inline]
    pub fn uniform_f64(&mut self) -> f64 {
        const SCALE: f64 = 1.0 / (1u64 << 53) as f64;
        (self.next_u64() >> 11) as f64 * SCALE
    }
}

/// `n` points uniformly distributed in `bounds` (each coordinate in [lo, hi)), equal masses
/// `total_mass / n`, every other field zeroed. The same `seed` gives the same particles.
///
/// The mean density is `total_mass / V`; pass `total_mass` = box volume for ρ = 1
/// ([`uniform_random_density_one`] does that). Runs in one pass over the particles without
/// allocating per point, so 10⁷ particles take well under a second.
///
/// # Errors
/// [`Error::InvalidParameter`] naming `particles` for `n == 0`, `box` for a box that is not
/// finite or has an edge ≤ 0, and `mass` for a `total_mass` that is not finite and > 0.
pub fn uniform_random(n: usize, bounds: Aabb, total_mass: f64, seed: u64) -> Result<Particles> {
    if n == 0 {
        return Err(Error::InvalidParameter {
            name: "particles".into(),
            message: "need at least one particle".into(),
        });
    }
    check_particle_count(n, "particles")?;
    let extent = validate_box(&bounds)?;
    if !(total_mass.is_finite() && total_mass > 0.0) {
        return Err(Error::InvalidParameter {
            name: "mass".into(),
            message: format!("total mass must be a finite number > 0, got {total_mass}"),
        });
    }
    let mut particles = Particles::zeroed(n);
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    for p in particles.position.iter_mut() {
        for k in 0..3 {
            // lo + u (hi − lo) with u < 1 can round up to hi; redraw those (probability ~2⁻⁵³).
            let mut x = bounds.lo[k] + rng.uniform_f64() * extent[k];
            while x >= bounds.hi[k] {
                x = bounds.lo[k] + rng.uniform_f64() * extent[k];
            }
            p[k] = x;
        }
    }
    particles.mass.fill(total_mass / n as f64);
    Ok(particles)
}

/// [`uniform_random`] with total mass equal to the box volume, so the mean density is ρ = 1 and
/// each mass is V/n = 1/n_number (n_number = n/V, the number density).
///
/// # Errors
/// As [`uniform_random`] (`particles`, `box`).
pub fn uniform_random_density_one(n: usize, bounds: Aabb, seed: u64) -> Result<Particles> {
    let extent = validate_box(&bounds)?;
    uniform_random(n, bounds, extent[0] * extent[1] * extent[2], seed)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit_box() -> Aabb {
        Aabb {
            lo: [0.0; 3],
            hi: [1.0; 3],
        }
    }

    #[test]
    fn xoshiro_reference_sequence() {
        // Reference: the C implementation (xoshiro256plusplus.c) from state s = {1, 2, 3, 4}.
        let mut rng = Xoshiro256PlusPlus { s: [1, 2, 3, 4] };
        let expected: [u64; 4] = [41943041, 58720359, 3588806011781223, 3591011842654386];
        for e in expected {
            assert_eq!(rng.next_u64(), e);
        }
    }

    #[test]
    fn splitmix_reference() {
        // SplitMix64 from seed 0: first output 0xe220a8397b1dcdaf (Vigna's splitmix64.c).
        let mut s = 0u64;
        assert_eq!(splitmix64(&mut s), 0xe220_a839_7b1d_cdaf);
    }

    #[test]
    fn uniform_f64_in_unit_interval_with_mean_half() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(7);
        let n = 100_000;
        let mut sum = 0.0;
        for _ in 0..n {
            let u = rng.uniform_f64();
            assert!((0.0..1.0).contains(&u));
            sum += u;
        }
        let mean = sum / n as f64;
        let sigma = (1.0 / 12.0 / n as f64).sqrt();
        assert!((mean - 0.5).abs() < 4.0 * sigma, "mean {mean}");
    }

    #[test]
    fn deterministic_for_a_seed_and_different_for_another() {
        let b = Aabb {
            lo: [-1.0, 0.0, 2.0],
            hi: [1.0, 0.5, 3.0],
        };
        let a1 = uniform_random(1000, b, 2.0, 42).unwrap();
        let a2 = uniform_random(1000, b, 2.0, 42).unwrap();
        let c = uniform_random(1000, b, 2.0, 43).unwrap();
        assert_eq!(a1, a2);
        assert_ne!(a1.position, c.position);
        let same = a1
            .position
            .iter()
            .zip(&c.position)
            .filter(|(p, q)| p == q)
            .count();
        assert_eq!(same, 0);
    }

    #[test]
    fn inside_box_equal_masses_and_mean_at_centre() {
        let b = Aabb {
            lo: [-1.0, 0.0, 2.0],
            hi: [3.0, 0.5, 3.0],
        };
        let n = 200_000;
        let p = uniform_random(n, b, 5.0, 1).unwrap();
        assert_eq!(p.len(), n);
        p.check_lengths().unwrap();
        let e = b.extent();
        let mut sum = [0.0; 3];
        for x in &p.position {
            for k in 0..3 {
                assert!(x[k] >= b.lo[k] && x[k] < b.hi[k]);
                sum[k] += x[k];
            }
        }
        for k in 0..3 {
            let mean = sum[k] / n as f64;
            let centre = 0.5 * (b.lo[k] + b.hi[k]);
            let sigma = e[k] / (12.0 * n as f64).sqrt();
            assert!(
                (mean - centre).abs() < 4.0 * sigma,
                "axis {k}: mean {mean}, centre {centre}"
            );
        }
        assert!(p.mass.iter().all(|&m| m == 5.0 / n as f64));
        let total: f64 = p.mass.iter().sum();
        assert!((total - 5.0).abs() < 1e-9);
    }

    #[test]
    fn density_one_mass_is_volume() {
        let b = Aabb {
            lo: [0.0; 3],
            hi: [2.0, 3.0, 4.0],
        };
        let p = uniform_random_density_one(1000, b, 3).unwrap();
        let total: f64 = p.mass.iter().sum();
        assert!((total - 24.0).abs() < 1e-10);
    }

    #[test]
    fn rejects_bad_parameters() {
        let name = |r: Result<Particles>| match r {
            Err(Error::InvalidParameter { name, .. }) => name,
            other => panic!("expected InvalidParameter, got {other:?}"),
        };
        assert_eq!(name(uniform_random(0, unit_box(), 1.0, 0)), "particles");
        assert_eq!(
            name(uniform_random(usize::MAX, unit_box(), 1.0, 0)),
            "particles"
        );
        assert_eq!(name(uniform_random(10, unit_box(), 0.0, 0)), "mass");
        assert_eq!(name(uniform_random(10, unit_box(), -1.0, 0)), "mass");
        assert_eq!(name(uniform_random(10, unit_box(), f64::NAN, 0)), "mass");
        assert_eq!(
            name(uniform_random(
                10,
                Aabb {
                    lo: [0.0; 3],
                    hi: [1.0, 0.0, 1.0]
                },
                1.0,
                0
            )),
            "box"
        );
        assert_eq!(
            name(uniform_random(
                10,
                Aabb {
                    lo: [0.0; 3],
                    hi: [1.0, f64::INFINITY, 1.0]
                },
                1.0,
                0
            )),
            "box"
        );
        assert_eq!(name(uniform_random(10, Aabb::EMPTY, 1.0, 0)), "box");
        assert_eq!(
            name(uniform_random_density_one(
                10,
                Aabb {
                    lo: [1.0; 3],
                    hi: [0.0; 3]
                },
                0
            )),
            "box"
        );
    }
}
