//! Point-explosion (Sedov–Taylor blast) initial conditions: a uniform, cold lattice at rest with an
//! energy E deposited as internal energy into the particles near the centre of the box.
//!
//! The energy is spread with the M4 kernel of an injection smoothing length h_inj, as Phantom's
//! `setup_sedov` and SWIFT's `SedovBlast_3D` examples do, so that the blast starts resolved over a
//! few smoothing lengths rather than on one particle:
//!
//! u_i = u₀ + E · W(|x_i − x_c|, h_inj) / Σ_j m_j W(|x_j − x_c|, h_inj),
//!
//! so Σ_i m_i (u_i − u₀) = E exactly (to round-off); u₀ = P₀ / ((γ − 1) ρ₀) is the cold background.
//!
//! The width matters with the symmetric energy equation (H3) of [`hydro`](crate::hydro): a cold
//! particle moving away from a hot neighbour is given half of the neighbour's P/ρ² work, which can
//! drive its u below 0, and the run's u ≥ 0 floor then creates energy. A profile spread over a few
//! lattice cells avoids it: with fcc, 20 cells per unit length and N_N = 48, an injection radius
//! 2h_inj = 0.142 floored u 408 times, 0.18 never; with 12 cells, 0.118 floored 1468 times
//! (+2 % energy by t = 0.03) and 0.18 never (measured; `examples/sedov/README.md`).
//!
//! The self-similar solution (Taylor 1950, Proc. R. Soc. A 201, 159; Sedov 1959, *Similarity and
//! Dimensional Methods in Mechanics*, ch. IV) puts the shock at R(t) = ξ₀ (E t² / ρ₀)^{1/5}, with
//! ξ₀ = 1.15167 for γ = 5/3 and 1.03278 for γ = 1.4 in three dimensions (`docs/VALIDATION.md`),
//! and a post-shock density (γ + 1)/(γ − 1) ρ₀ = 4 ρ₀ for γ = 5/3. It holds while the swept-up
//! mass dominates the injected mass and the background pressure is negligible (P₀ ≪ the
//! post-shock pressure).
//!
//! Dependencies: [`lattice`](mod@super::lattice), [`kernel`](crate::kernel), [`error`](crate::error).

use super::lattice::one;
use super::lattice::{lattice_cells, LatticeKind};
use super::{Demand, SetUp};
use crate::error::{Error, Result};
use crate::kernel::{Kernel, M4};
use crate::math::Aabb;
use crate::params::{at_least_one, non_negative, positive_above, RunParameters};
use crate::particles::Particles;
use serde::Deserialize;
use std::path::Path;

/// ξ₀ of the 3D Sedov–Taylor solution for γ = 5/3 (`docs/VALIDATION.md`; Sedov 1959, ch. IV).
pub const SEDOV_XI0_GAMMA_5_3: f64 = 1.15167;
/// ξ₀ of the 3D Sedov–Taylor solution for γ = 1.4 (`docs/VALIDATION.md`; Taylor 1950).
pub const SEDOV_XI0_GAMMA_1_4: f64 = 1.03278;

/// The shock radius of the self-similar point explosion, R(t) = ξ₀ (E t² / ρ₀)^{1/5}
/// (Taylor 1950; Sedov 1959). With E = ρ₀ = 1, γ = 5/3: R(0.1) = 0.45849.
pub fn sedov_taylor_radius(energy: f64, density: f64, time: f64, xi0: f64) -> f64 {
    xi0 * (energy * time * time / density).powf(0.2)
}

/// The blast: background state and injected energy.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Blast {
    /// Background density ρ₀.
    pub density: f64,
    /// Background pressure P₀ (≥ 0; small against the post-shock pressure).
    pub background_pressure: f64,
    /// Energy E injected as internal energy.
    pub energy: f64,
    /// Support radius 2 h_inj of the M4 kernel that spreads the energy.
    pub injection_radius: f64,
}

/// A Sedov blast in `bounds`: a `kind` lattice of `resolution` unit cells per unit length
/// (⌊L_k · resolution⌉ cells along axis k), masses scaled to density `blast.density`, at rest, with
/// u = u₀ + the kernel-weighted share of `blast.energy` (module docs) around the box centre.
///
/// # Errors
/// [`Error::InvalidParameter`] naming the parameter (`initial.density`, `initial.energy`,
/// `initial.background_pressure`, `initial.injection_radius`, `initial.resolution`, `eos.gamma`)
/// when a value is out of range, when the injection sphere does not fit inside the box, or when it
/// holds no particle.
pub fn sedov_blast(
    kind: LatticeKind,
    resolution: usize,
    bounds: Aabb,
    blast: &Blast,
    gamma: f64,
) -> Result<Particles> {
    let bad = |name: &str, message: String| Error::InvalidParameter {
        name: name.into(),
        message,
    };
    if !(blast.density.is_finite() && blast.density > 0.0) {
        return Err(bad(
            "initial.density",
            format!("must be a finite number > 0, got {}", blast.density),
        ));
    }
    if !(blast.energy.is_finite() && blast.energy > 0.0) {
        return Err(bad(
            "initial.energy",
            format!("must be a finite number > 0, got {}", blast.energy),
        ));
    }
    if !(blast.background_pressure.is_finite() && blast.background_pressure >= 0.0) {
        return Err(bad(
            "initial.background_pressure",
            format!(
                "must be a finite number ≥ 0, got {}",
                blast.background_pressure
            ),
        ));
    }
    if !(gamma.is_finite() && gamma > 1.0) {
        return Err(bad("eos.gamma", format!("must be > 1, got {gamma}")));
    }
    if resolution == 0 {
        return Err(bad("initial.resolution", "must be at least 1".into()));
    }
    let extent = bounds.extent();
    let half_edge = 0.5 * extent.iter().fold(f64::INFINITY, |a, &e| a.min(e));
    if !(blast.injection_radius.is_finite()
        && blast.injection_radius > 0.0
        && blast.injection_radius < half_edge)
    {
        return Err(bad(
            "initial.injection_radius",
            format!(
                "must be > 0 and below half the shortest box edge ({half_edge}), got {}",
                blast.injection_radius
            ),
        ));
    }
    let cells: [usize; 3] =
        std::array::from_fn(|k| ((extent[k] * resolution as f64).round() as usize).max(1));
    let mut p = lattice_cells(kind, cells, bounds)?;
    for m in p.mass.iter_mut() {
        *m *= blast.density;
    }
    let centre: [f64; 3] = std::array::from_fn(|k| 0.5 * (bounds.lo[k] + bounds.hi[k]));
    let h_inj = blast.injection_radius / M4.support();
    let weight: Vec<f64> = p
        .position
        .iter()
        .map(|x| {
            let r2 = (0..3)
                .map(|k| (x[k] - centre[k]) * (x[k] - centre[k]))
                .sum::<f64>();
            M4.w(r2.sqrt(), h_inj)
        })
        .collect();
    let norm: f64 = weight.iter().zip(&p.mass).map(|(w, m)| w * m).sum();
    if norm.is_nan() || norm <= 0.0 {
        return Err(bad("initial.injection_radius", format!("the injection sphere of radius {} holds no particle; make it larger than the lattice spacing", blast.injection_radius)));
    }
    let u0 = blast.background_pressure / ((gamma - 1.0) * blast.density);
    for (u, w) in p.internal_energy.iter_mut().zip(&weight) {
        *u = u0 + blast.energy * w / norm;
    }
    Ok(p)
}

/// `kind = "sedov"`: a Sedov–Taylor point explosion filling the boundary box; needs an ideal-gas
/// EOS. Defaults: E = 1 into ρ₀ = 1, P₀ = 10⁻⁶, fcc.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SedovSetup {
    /// sc | bcc | fcc | hcp.
    #[serde(default = "fcc")]
    pub lattice: LatticeKind,
    /// Lattice cells per unit length.
    pub resolution: usize,
    /// Background density ρ₀.
    #[serde(default = "one")]
    pub density: f64,
    /// Background pressure P₀.
    #[serde(default = "cold_pressure")]
    pub background_pressure: f64,
    /// Injected energy E.
    #[serde(default = "one")]
    pub energy: f64,
    /// Support radius 2 h_inj of the M4 kernel that spreads E. Keep a few lattice spacings: a
    /// narrower profile leaves cold particles beside hot ones, which the symmetric energy equation
    /// drives below u = 0 (module docs).
    pub injection_radius: f64,
}

pub(crate) fn fcc() -> LatticeKind {
    LatticeKind::Fcc
}
pub(crate) fn cold_pressure() -> f64 {
    1e-6
}

impl SetUp for SedovSetup {
    fn validate(&self, run: &RunParameters) -> Result<()> {
        run.ideal_gamma("a Sedov blast")?;
        run.boundary_box("a Sedov blast")?;
        at_least_one("initial.resolution", self.resolution)?;
        positive_above("initial.density", self.density, 0.0)?;
        positive_above("initial.energy", self.energy, 0.0)?;
        non_negative("initial.background_pressure", self.background_pressure)?;
        positive_above("initial.injection_radius", self.injection_radius, 0.0)
    }

    fn demand(&self, run: &RunParameters) -> Option<Demand> {
        let extent = run.boundary_box("a Sedov blast").ok()?.extent();
        Some(Demand::new(
            "initial.resolution",
            self.resolution,
            super::box_lattice_sites(self.lattice, self.resolution, extent),
        ))
    }

    fn build(&self, run: &RunParameters, _base: &Path) -> Result<Particles> {
        let blast = Blast {
            density: self.density,
            background_pressure: self.background_pressure,
            energy: self.energy,
            injection_radius: self.injection_radius,
        };
        sedov_blast(
            self.lattice,
            self.resolution,
            run.boundary_box("a Sedov blast")?,
            &blast,
            run.ideal_gamma("a Sedov blast")?,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit_box() -> Aabb {
        Aabb {
            lo: [-0.5; 3],
            hi: [0.5; 3],
        }
    }

    fn blast() -> Blast {
        Blast {
            density: 2.0,
            background_pressure: 1e-6,
            energy: 1.0,
            injection_radius: 0.1,
        }
    }

    #[test]
    fn injected_energy_is_exact_and_centred() {
        for kind in [LatticeKind::Sc, LatticeKind::Fcc] {
            let p = sedov_blast(kind, 12, unit_box(), &blast(), 5.0 / 3.0).unwrap();
            let mass: f64 = p.mass.iter().sum();
            assert!((mass - 2.0).abs() < 1e-12);
            let u0 = 1e-6 / ((5.0 / 3.0 - 1.0) * 2.0);
            let injected: f64 = p
                .mass
                .iter()
                .zip(&p.internal_energy)
                .map(|(m, u)| m * (u - u0))
                .sum();
            assert!((injected - 1.0).abs() < 1e-14, "{kind:?}: {injected}");
            // The energy-weighted centre is the box centre (the lattice is symmetric about it).
            for k in 0..3 {
                let c: f64 = (0..p.len())
                    .map(|i| p.mass[i] * (p.internal_energy[i] - u0) * p.position[i][k])
                    .sum();
                assert!(c.abs() < 1e-14, "{kind:?} axis {k}: {c}");
            }
            // Outside the injection sphere only the background is left.
            for (x, u) in p.position.iter().zip(&p.internal_energy) {
                if x.iter().map(|c| c * c).sum::<f64>().sqrt() >= 0.1 {
                    assert_eq!(*u, u0);
                }
            }
            assert!(p.velocity.iter().all(|v| *v == [0.0; 3]));
        }
    }

    #[test]
    fn radius_formula_matches_validation() {
        let r = sedov_taylor_radius(1.0, 1.0, 0.1, SEDOV_XI0_GAMMA_5_3);
        assert!((r - 0.45849).abs() < 1e-5, "{r}");
        let r = sedov_taylor_radius(1.0, 1.0, 0.05, SEDOV_XI0_GAMMA_5_3);
        assert!((r - 0.34747).abs() < 1e-5, "{r}");
    }

    #[test]
    fn bad_values_name_the_parameter() {
        let name = |r: Result<Particles>| match r {
            Err(Error::InvalidParameter { name, .. }) => name,
            other => panic!("{other:?}"),
        };
        let b = blast();
        let run = |b: Blast| sedov_blast(LatticeKind::Sc, 8, unit_box(), &b, 5.0 / 3.0);
        assert_eq!(name(run(Blast { energy: 0.0, ..b })), "initial.energy");
        assert_eq!(name(run(Blast { density: -1.0, ..b })), "initial.density");
        assert_eq!(
            name(run(Blast {
                background_pressure: f64::NAN,
                ..b
            })),
            "initial.background_pressure"
        );
        assert_eq!(
            name(run(Blast {
                injection_radius: 0.6,
                ..b
            })),
            "initial.injection_radius"
        );
        // Between lattice sites (sc with 8 cells: the nearest site is √3/16 ≈ 0.108 from the centre).
        assert_eq!(
            name(run(Blast {
                injection_radius: 0.05,
                ..b
            })),
            "initial.injection_radius"
        );
        assert_eq!(
            name(sedov_blast(LatticeKind::Sc, 0, unit_box(), &b, 5.0 / 3.0)),
            "initial.resolution"
        );
        assert_eq!(
            name(sedov_blast(LatticeKind::Sc, 8, unit_box(), &b, 1.0)),
            "eos.gamma"
        );
    }
}
