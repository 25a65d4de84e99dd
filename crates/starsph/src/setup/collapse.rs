//! The Evrard (1988, MNRAS 235, 911) adiabatic collapse: a cold gas sphere of mass M and radius R
//! at rest, with ρ(r) = M / (2π R² r) inside R, so that the enclosed mass is M(r) = M (r/R)².
//! With G = M = R = 1 and u = 0.05 (γ = 5/3) it falls in, bounces near t ≈ 0.9 and settles into
//! a virialised core (Evrard 1988, §3; `docs/VALIDATION.md`). Initially
//! E_pot = −∫ G M(r) dM / r = −(2/3) G M²/R, E_th = M u = 0.05, E_kin = 0.
//!
//! Equal-mass particles: a uniform lattice sphere of radius R stretched radially so that the mass
//! fraction inside each site is kept. A site at radius r_u of the uniform sphere (mass fraction
//! (r_u/R)³) goes to r with (r/R)² = (r_u/R)³, r = R (r_u/R)^{3/2}.
//!
//! Dependencies: [`lattice`](mod@super::lattice), [`particles`](crate::particles), [`error`](crate::error).

use super::blast::fcc;
use super::lattice::one;
use super::lattice::{lattice_sphere, LatticeKind};
use super::{Demand, SetUp};
use crate::error::{Error, Result};
use crate::params::{at_least_one, bad, non_negative, positive_above, RunParameters};
use crate::particles::Particles;
use serde::Deserialize;
use std::path::Path;

/// Gravitational energy of the Evrard sphere, −(2/3) G M²/R (Evrard 1988, §3):
/// E = −∫₀^R G M(r) (dM/dr) dr / r with M(r) = M (r/R)², dM/dr = 2 M r / R².
pub fn evrard_potential_energy(g: f64, mass: f64, radius: f64) -> f64 {
    -2.0 / 3.0 * g * mass * mass / radius
}

/// The Evrard sphere: the sites of a `kind` lattice of `resolution` cells per unit length inside
/// the unit sphere, stretched to ρ ∝ 1/r (module doc) and scaled to `radius`, equal masses summing
/// to `mass`, at rest, u = `internal_energy` everywhere.
///
/// # Errors
/// [`Error::InvalidParameter`] naming `initial.mass`, `initial.radius`, `initial.internal_energy`
/// or `initial.resolution` (see [`lattice_sphere`]).
pub fn evrard_sphere(
    kind: LatticeKind,
    resolution: usize,
    mass: f64,
    radius: f64,
    internal_energy: f64,
) -> Result<Particles> {
    let bad = |name: &str, message: String| Error::InvalidParameter {
        name: name.into(),
        message,
    };
    if !(mass.is_finite() && mass > 0.0) {
        return Err(bad(
            "initial.mass",
            format!("must be a finite number > 0, got {mass}"),
        ));
    }
    if !(radius.is_finite() && radius > 0.0) {
        return Err(bad(
            "initial.radius",
            format!("must be a finite number > 0, got {radius}"),
        ));
    }
    if !(internal_energy.is_finite() && internal_energy >= 0.0) {
        return Err(bad(
            "initial.internal_energy",
            format!("must be a finite number ≥ 0, got {internal_energy}"),
        ));
    }
    let mut p = lattice_sphere(kind, resolution, 1.0)?;
    let n = p.len();
    for x in &mut p.position {
        let r_u = x.iter().map(|c| c * c).sum::<f64>().sqrt();
        // r/R = (r_u)^{3/2}: scale the site by R r_u^{1/2}.
        let scale = radius * r_u.sqrt();
        *x = x.map(|c| c * scale);
    }
    p.mass.fill(mass / n as f64);
    p.internal_energy.fill(internal_energy);
    Ok(p)
}

/// `kind = "evrard"`: the Evrard (1988) collapse, a cold sphere at rest with ρ ∝ 1/r; open
/// boundaries, ideal gas, `[gravity]` needed. Defaults: M = R = 1, u = 0.05, fcc.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct EvrardSetup {
    /// sc | bcc | fcc | hcp.
    #[serde(default = "fcc")]
    pub lattice: LatticeKind,
    /// Lattice cells per unit length of the unit sphere before the stretch.
    pub resolution: usize,
    /// Mass M.
    #[serde(default = "one")]
    pub mass: f64,
    /// Radius R.
    #[serde(default = "one")]
    pub radius: f64,
    /// Specific internal energy u.
    #[serde(default = "evrard_internal_energy")]
    pub internal_energy: f64,
}

fn evrard_internal_energy() -> f64 {
    0.05
}

impl SetUp for EvrardSetup {
    fn validate(&self, run: &RunParameters) -> Result<()> {
        at_least_one("initial.resolution", self.resolution)?;
        positive_above("initial.mass", self.mass, 0.0)?;
        positive_above("initial.radius", self.radius, 0.0)?;
        non_negative("initial.internal_energy", self.internal_energy)?;
        if run.gravity.is_none() {
            return Err(bad(
                "gravity",
                "an Evrard collapse needs self-gravity: add a [gravity] section".into(),
            ));
        }
        run.ideal_gamma("an Evrard collapse")?;
        Ok(())
    }

    fn demand(&self, _run: &RunParameters) -> Option<Demand> {
        // The unit sphere's cube of cells, before the stretch (see `evrard_sphere`).
        Some(Demand::new(
            "initial.resolution",
            self.resolution,
            super::lattice::lattice_sphere_sites(self.lattice, self.resolution, 1.0),
        ))
    }

    fn build(&self, _run: &RunParameters, _base: &Path) -> Result<Particles> {
        evrard_sphere(
            self.lattice,
            self.resolution,
            self.mass,
            self.radius,
            self.internal_energy,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn enclosed_mass_follows_r_squared() {
        let p = evrard_sphere(LatticeKind::Fcc, 12, 2.0, 3.0, 0.05).unwrap();
        let total: f64 = p.mass.iter().sum();
        assert!((total - 2.0).abs() < 1e-12);
        let mut r: Vec<f64> = p
            .position
            .iter()
            .map(|x| x.iter().map(|c| c * c).sum::<f64>().sqrt())
            .collect();
        r.sort_by(f64::total_cmp);
        assert!(r[r.len() - 1] <= 3.0 * (1.0 + 1e-12));
        // M(<r)/M against (r/R)²: the lattice's discreteness at the surface is a few per cent of
        // one shell; 1/N of the count per site.
        let n = r.len() as f64;
        for q in [0.2, 0.4, 0.6, 0.8] {
            let inside = r.iter().filter(|&&ri| ri < q * 3.0).count() as f64 / n;
            assert!(
                (inside - q * q).abs() < 0.03,
                "M(<{q} R) = {inside} vs {}",
                q * q
            );
        }
    }

    #[test]
    fn potential_energy_of_the_profile() {
        // −∫ G M(r) dM/r by the midpoint rule against the closed form.
        let (g, m, big_r) = (1.0, 1.0, 1.0);
        let k = 100_000;
        let dr = big_r / k as f64;
        let e: f64 = (0..k)
            .map(|i| {
                let r = (i as f64 + 0.5) * dr;
                -g * m * (r / big_r).powi(2) * (2.0 * m * r / (big_r * big_r)) / r * dr
            })
            .sum();
        assert!((e - evrard_potential_energy(g, m, big_r)).abs() < 1e-9);
    }

    #[test]
    fn bad_parameters_name_the_key() {
        for (m, r, u, key) in [
            (0.0, 1.0, 0.05, "initial.mass"),
            (1.0, f64::NAN, 0.05, "initial.radius"),
            (1.0, 1.0, -1.0, "initial.internal_energy"),
        ] {
            match evrard_sphere(LatticeKind::Fcc, 4, m, r, u) {
                Err(Error::InvalidParameter { name, .. }) => assert_eq!(name, key),
                other => panic!("{other:?}"),
            }
        }
    }
}
