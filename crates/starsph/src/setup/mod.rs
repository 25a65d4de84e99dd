//! Particle generators: the initial conditions of the test problems.
//!
//! | function | what it makes |
//! |---|---|
//! | [`lattice()`] / [`lattice_cells`] | simple cubic, bcc, fcc or hcp lattice filling a box, ρ = 1 |
//! | [`uniform_random`] / [`uniform_random_density_one`] | Poisson (uniform random) points in a box |
//! | [`plummer`] / [`clumps`] | strongly clustered sets (Plummer sphere; clumps, sheet, coincident pairs) |
//! | [`vortex::gresho_vortex`] | the Gresho–Chan vortex in a thin periodic slab |
//! | [`implosion::noh_implosion`] | the spherical Noh implosion: a cold sphere falling in at speed v₀ |
//! | [`collision::two_stars`] | two stars on a Keplerian orbit (parabolic, hyperbolic, elliptic, circular) |
//! | [`collapse::evrard_sphere`] | the Evrard collapse: a cold sphere at rest with ρ ∝ 1/r |
//! | [`lattice::lattice_sphere`] | the sites of a lattice inside a sphere about the origin |
//! | [`spherical::uniform_sphere`] / [`spherical::polytrope_n1`] | random spheres with analytic potentials (uniform; n = 1 polytrope) |
//! | [`star`] | stars: Lane–Emden polytropes, text and MESA profiles, hcp placement (stretch or equal spacing), the pre-run check |
//!
//! Every generator returns a [`Particles`](crate::Particles) store with positions and equal masses
//! set and every other field zeroed; smoothing lengths are left for [`smoothing`](crate::smoothing).
//! Results are deterministic: a lattice depends only on its arguments, a random set on its seed
//! (xoshiro256++, [`random::Xoshiro256PlusPlus`]).
//!
//! References: Blackman & Vigna (2018, arXiv:1805.01407) for the generator; lattice geometry as in
//! any solid-state text (e.g. Kittel, *Introduction to Solid State Physics*, ch. 1). The lattice
//! densities are tabulated in `docs/VALIDATION.md`.
//!
//! Dependencies: [`error`](crate::error), [`math`](crate::math), [`particles`](crate::particles).

pub mod blast;
pub mod clustered;
pub mod collapse;
pub mod collision;
pub mod implosion;
pub mod lattice;
pub mod random;
pub mod spherical;
pub mod star;
pub mod tube;
pub mod vortex;

pub use clustered::{clumps, plummer};
pub use lattice::{lattice, lattice_cell_counts, lattice_cells, LatticeKind};
pub use random::{uniform_random, uniform_random_density_one, Xoshiro256PlusPlus};

use crate::error::{Error, Result};
use crate::math::{Aabb, Vec3};

/// Checks that `bounds` is a usable box (finite corners, every edge > 0, finite volume) and
/// returns its edge lengths. The error names the parameter `box`.
pub(crate) fn validate_box(bounds: &Aabb) -> Result<Vec3> {
    let bad = |message: String| Error::InvalidParameter {
        name: "box".into(),
        message,
    };
    for k in 0..3 {
        if !(bounds.lo[k].is_finite() && bounds.hi[k].is_finite()) {
            return Err(bad(format!(
                "corners must be finite, got lo = {:?}, hi = {:?}",
                bounds.lo, bounds.hi
            )));
        }
    }
    let extent = bounds.extent();
    for (k, axis) in ["x", "y", "z"].into_iter().enumerate() {
        if extent[k].is_nan() || extent[k] <= 0.0 {
            return Err(bad(format!(
                "edge along {axis} must be > 0, got {} (lo = {:?}, hi = {:?})",
                extent[k], bounds.lo, bounds.hi
            )));
        }
    }
    let volume = extent[0] * extent[1] * extent[2];
    if !(volume.is_finite() && volume > 0.0) {
        return Err(bad(format!("volume must be finite and > 0, got {volume}")));
    }
    Ok(extent)
}

/// Checks that `n` particles fit in memory-addressable arrays (n · 24 bytes ≤ isize::MAX), so that
/// allocating them cannot overflow; the error names `name`.
pub(crate) fn check_particle_count(n: usize, name: &str) -> Result<()> {
    let fits = n
        .checked_mul(std::mem::size_of::<Vec3>())
        .is_some_and(|bytes| bytes <= isize::MAX as usize);
    if fits {
        Ok(())
    } else {
        Err(Error::InvalidParameter {
            name: name.into(),
            message: format!("{n} particles are more than can be stored"),
        })
    }
}
