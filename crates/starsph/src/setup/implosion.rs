//! The spherical Noh implosion (Noh 1987, J. Comput. Phys. 72, 78): a cold, uniform ideal gas of
//! density ρ₀ moving radially inwards with speed v₀ everywhere (0 at the exact centre).
//!
//! The exact solution for γ = 5/3 in three dimensions (Noh 1987, §5; `docs/VALIDATION.md`): a
//! shock leaves the centre at speed v₀/3, r_s = v₀ t / 3; behind it the gas is at rest with
//!
//! ρ₂ = ρ₀ ((γ + 1)/(γ − 1))³ = 64 ρ₀,  u₂ = v₀²/2,  P₂ = (γ − 1) ρ₂ u₂ = 64/3 ρ₀ v₀² = 21.33;
//!
//! ahead of it the cold gas falls in ballistically and is compressed by the convergence alone,
//! ρ(r, t) = ρ₀ (1 + v₀ t / r)² (r > r_s).
//!
//! The particles are a lattice inside a sphere of radius R₀ about the origin (open boundaries, no
//! outside matter). The cold gas is pressure-free, so the missing outside does not act on the
//! interior until the edge's infall, r = R₀ − v₀ t, and its kernel support reach it: with R₀ = 1
//! the region r < 0.4 is untouched to t ≈ 0.6 minus a couple of smoothing lengths. The lattice
//! is built in a box [−L, L]³ with the origin at a cell corner (sc, bcc and fcc are then
//! symmetric under x → −x, so the initial momentum is zero to round-off).
//!
//! Dependencies: [`lattice`](mod@super::lattice), [`particles`](crate::particles), [`error`](crate::error).

use super::blast::{cold_pressure, fcc};
use super::lattice::one;
use super::lattice::{lattice_sphere, LatticeKind};
use super::{Demand, SetUp};
use crate::error::{Error, Result};
use crate::params::{at_least_one, bad, non_negative, positive_above, RunParameters};
use crate::particles::Particles;
use serde::Deserialize;
use std::path::Path;

/// Post-shock density ρ₂/ρ₀ = ((γ + 1)/(γ − 1))³ of the spherical Noh problem (Noh 1987): 64 for
/// γ = 5/3.
pub fn noh_post_shock_density(gamma: f64) -> f64 {
    ((gamma + 1.0) / (gamma - 1.0)).powi(3)
}

/// Shock radius of the spherical Noh problem, r_s = (γ − 1) v₀ t / 2 (Noh 1987): t/3 for γ = 5/3,
/// v₀ = 1.
pub fn noh_shock_radius(gamma: f64, speed: f64, time: f64) -> f64 {
    0.5 * (gamma - 1.0) * speed * time
}

/// Pre-shock density of the spherical Noh problem, ρ₀ (1 + v₀ t / r)² (Noh 1987), r > r_s.
pub fn noh_pre_shock_density(density: f64, speed: f64, time: f64, r: f64) -> f64 {
    let f = 1.0 + speed * time / r;
    density * f * f
}

/// The exact state (ρ, v_r, P) of the spherical Noh problem at radius `r` and time `t` (Noh 1987;
/// see the module doc): behind the shock ρ₀((γ + 1)/(γ − 1))³, at rest, P = (γ − 1)ρ₂ v₀²/2;
/// ahead of it ρ₀(1 + v₀t/r)², v_r = −v₀, and the cold pressure compressed adiabatically,
/// P₀ (ρ/ρ₀)^γ.
pub fn noh_exact(imp: &Implosion, gamma: f64, r: f64, t: f64) -> (f64, f64, f64) {
    if r < noh_shock_radius(gamma, imp.speed, t) {
        let density = imp.density * noh_post_shock_density(gamma);
        (
            density,
            0.0,
            (gamma - 1.0) * density * 0.5 * imp.speed * imp.speed,
        )
    } else {
        let density = noh_pre_shock_density(imp.density, imp.speed, t, r);
        (
            density,
            -imp.speed,
            imp.background_pressure * (density / imp.density).powf(gamma),
        )
    }
}

/// The implosion: the uniform inflowing state and the radius of the sphere.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Implosion {
    /// Density ρ₀.
    pub density: f64,
    /// Pressure P₀ (≥ 0; tiny against the post-shock 64/3 ρ₀ v₀²).
    pub background_pressure: f64,
    /// Inflow speed v₀ (> 0).
    pub speed: f64,
    /// Radius R₀ of the sphere of particles.
    pub radius: f64,
}

/// The Noh implosion: the sites of a `kind` lattice of `resolution` unit cells per unit length
/// within `imp.radius` of the origin, masses for density `imp.density`, velocity −v₀ r̂ (0 at the
/// origin), u = P₀ / ((γ − 1) ρ₀).
///
/// # Errors
/// [`Error::InvalidParameter`] naming the parameter (`initial.density`, `initial.speed`,
/// `initial.background_pressure`, `initial.radius`, `initial.resolution`, `eos.gamma`) when a
/// value is out of range or the lattice would be too large (see [`lattice_sphere`]).
pub fn noh_implosion(
    kind: LatticeKind,
    resolution: usize,
    imp: &Implosion,
    gamma: f64,
) -> Result<Particles> {
    let bad = |name: &str, message: String| Error::InvalidParameter {
        name: name.into(),
        message,
    };
    if !(imp.density.is_finite() && imp.density > 0.0) {
        return Err(bad(
            "initial.density",
            format!("must be a finite number > 0, got {}", imp.density),
        ));
    }
    if !(imp.speed.is_finite() && imp.speed > 0.0) {
        return Err(bad(
            "initial.speed",
            format!("must be a finite number > 0, got {}", imp.speed),
        ));
    }
    if !(imp.background_pressure.is_finite() && imp.background_pressure >= 0.0) {
        return Err(bad(
            "initial.background_pressure",
            format!(
                "must be a finite number ≥ 0, got {}",
                imp.background_pressure
            ),
        ));
    }
    if !(gamma.is_finite() && gamma > 1.0) {
        return Err(bad("eos.gamma", format!("must be > 1, got {gamma}")));
    }
    let mut p = lattice_sphere(kind, resolution, imp.radius)?;
    for m in &mut p.mass {
        *m *= imp.density;
    }
    for (v, x) in p.velocity.iter_mut().zip(&p.position) {
        let r = x.iter().map(|c| c * c).sum::<f64>().sqrt();
        *v = if r > 0.0 {
            x.map(|c| -imp.speed * c / r)
        } else {
            [0.0; 3]
        };
    }
    p.internal_energy
        .fill(imp.background_pressure / ((gamma - 1.0) * imp.density));
    Ok(p)
}

/// `kind = "noh"`: the spherical Noh implosion (Noh 1987), a sphere of radius R₀ about the origin
/// cut from a lattice, falling in radially at speed v₀; open boundaries (no periodic axis), an
/// ideal-gas EOS. Defaults: ρ₀ = 1, v₀ = 1, P₀ = 10⁻⁶, R₀ = 1, fcc.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct NohSetup {
    /// sc | bcc | fcc | hcp.
    #[serde(default = "fcc")]
    pub lattice: LatticeKind,
    /// Lattice cells per unit length.
    pub resolution: usize,
    /// Radius R₀ of the sphere.
    #[serde(default = "one")]
    pub radius: f64,
    /// Density ρ₀.
    #[serde(default = "one")]
    pub density: f64,
    /// Inflow speed v₀.
    #[serde(default = "one")]
    pub speed: f64,
    /// Pressure P₀ of the cold gas.
    #[serde(default = "cold_pressure")]
    pub background_pressure: f64,
}

impl NohSetup {
    /// The implosion's state ([`Implosion`]).
    pub fn implosion(&self) -> Implosion {
        Implosion {
            density: self.density,
            background_pressure: self.background_pressure,
            speed: self.speed,
            radius: self.radius,
        }
    }
}

impl SetUp for NohSetup {
    fn validate(&self, run: &RunParameters) -> Result<()> {
        if run.boundary.periodic.iter().any(|&p| p) {
            return Err(bad("boundary.periodic", "a Noh implosion has open boundaries: leave out [boundary] periodic (or set it to [false, false, false])".into()));
        }
        run.ideal_gamma("a Noh implosion")?;
        at_least_one("initial.resolution", self.resolution)?;
        positive_above("initial.radius", self.radius, 0.0)?;
        positive_above("initial.density", self.density, 0.0)?;
        positive_above("initial.speed", self.speed, 0.0)?;
        non_negative("initial.background_pressure", self.background_pressure)
    }

    fn demand(&self, _run: &RunParameters) -> Option<Demand> {
        Some(Demand::new(
            "initial.resolution",
            self.resolution,
            super::lattice::lattice_sphere_sites(self.lattice, self.resolution, self.radius),
        ))
    }

    fn build(&self, run: &RunParameters, _base: &Path) -> Result<Particles> {
        noh_implosion(
            self.lattice,
            self.resolution,
            &self.implosion(),
            run.ideal_gamma("a Noh implosion")?,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn imp() -> Implosion {
        Implosion {
            density: 2.0,
            background_pressure: 1e-6,
            speed: 1.5,
            radius: 1.0,
        }
    }

    #[test]
    fn sphere_is_symmetric_and_infalling() {
        for kind in [LatticeKind::Sc, LatticeKind::Bcc, LatticeKind::Fcc] {
            let p = noh_implosion(kind, 8, &imp(), 5.0 / 3.0).unwrap();
            let mass: f64 = p.mass.iter().sum();
            let sphere = 2.0 * 4.0 / 3.0 * std::f64::consts::PI;
            assert!(
                (mass / sphere - 1.0).abs() < 0.05,
                "{kind:?}: mass {mass} vs {sphere}"
            );
            let scale: f64 = p.mass.iter().sum::<f64>() * 1.5;
            for k in 0..3 {
                let q: f64 = (0..p.len()).map(|i| p.mass[i] * p.velocity[i][k]).sum();
                assert!(q.abs() < 1e-13 * scale, "{kind:?} axis {k}: momentum {q}");
            }
            for (x, v) in p.position.iter().zip(&p.velocity) {
                let r = x.iter().map(|c| c * c).sum::<f64>().sqrt();
                assert!(r <= 1.0);
                let speed = v.iter().map(|c| c * c).sum::<f64>().sqrt();
                if r > 0.0 {
                    assert!((speed - 1.5).abs() < 1e-14);
                    assert!((0..3).map(|k| v[k] * x[k]).sum::<f64>() < 0.0);
                } else {
                    assert_eq!(speed, 0.0);
                }
            }
            let u0 = 1e-6 / (2.0 / 3.0 * 2.0);
            assert!(p.internal_energy.iter().all(|&u| (u - u0).abs() < 1e-20));
        }
    }

    #[test]
    fn exact_solution_values() {
        assert!((noh_post_shock_density(5.0 / 3.0) - 64.0).abs() < 1e-12);
        assert!((noh_shock_radius(5.0 / 3.0, 1.0, 0.6) - 0.2).abs() < 1e-15);
        assert!((noh_pre_shock_density(1.0, 1.0, 0.6, 0.2) - 16.0).abs() < 1e-12);
    }

    #[test]
    fn bad_values_name_the_parameter() {
        let name = |r: Result<Particles>| match r {
            Err(Error::InvalidParameter { name, .. }) => name,
            other => panic!("{other:?}"),
        };
        let b = imp();
        let run = |b: Implosion| noh_implosion(LatticeKind::Fcc, 8, &b, 5.0 / 3.0);
        assert_eq!(
            name(run(Implosion { density: 0.0, ..b })),
            "initial.density"
        );
        assert_eq!(name(run(Implosion { speed: -1.0, ..b })), "initial.speed");
        assert_eq!(
            name(run(Implosion {
                background_pressure: f64::NAN,
                ..b
            })),
            "initial.background_pressure"
        );
        assert_eq!(name(run(Implosion { radius: 0.0, ..b })), "initial.radius");
        assert_eq!(
            name(noh_implosion(LatticeKind::Fcc, 0, &b, 5.0 / 3.0)),
            "initial.resolution"
        );
        assert_eq!(
            name(noh_implosion(LatticeKind::Fcc, 8, &b, 1.0)),
            "eos.gamma"
        );
    }
}
