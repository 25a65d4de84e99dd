//! Gresho–Chan vortex initial conditions: a steady, rotating flow in which the pressure gradient
//! balances the centrifugal force exactly, dP/dr = ρ v_φ²/r, so the exact solution at every time is
//! the initial state. A test of how well a scheme keeps a shear flow in equilibrium (SPH's
//! artificial viscosity and its E₀ error spread the velocity profile).
//!
//! The vortex (Gresho & Chan 1990, Int. J. Numer. Meth. Fluids 11, 621; in this form Liska &
//! Wendroff 2003, SIAM J. Sci. Comput. 25, 995, and Springel 2010, MNRAS 401, 791;
//! `docs/VALIDATION.md`), with r the distance from the axis in the x–y plane:
//!
//! | r | v_φ(r) | P(r) |
//! |---|---|---|
//! | r < 0.2 | 5r | P₀ + 12.5 r² |
//! | 0.2 ≤ r < 0.4 | 2 − 5r | P₀ + 12.5 r² + 4 − 20r + 4 ln(5r) |
//! | r ≥ 0.4 | 0 | P₀ − 2 + 4 ln 2 |
//!
//! for ρ = 1, γ = 5/3, P₀ = 5. The pressure is continuous (at r = 0.2: P₀ + 0.5; at r = 0.4:
//! P₀ + 2 − 8 + 4 + 4 ln 2 = P₀ − 2 + 4 ln 2) and follows from the velocity by integrating
//! dP/dr = ρ v_φ²/r from P(0) = P₀; for a density ρ ≠ 1 the part above P₀ scales with ρ.
//!
//! In three dimensions the flow is a slab: the vortex axis is along z through the box centre, and
//! the box is periodic in every axis with a thin z extent (a few smoothing lengths: the ghost
//! images of [`boundary`](crate::boundary) need every periodic edge longer than the kernel support).
//! The particles sit on a lattice at rest in z, with u = P(r) / ((γ − 1) ρ).
//!
//! Dependencies: [`lattice`](mod@super::lattice), [`error`](crate::error).

use super::lattice::one;
use super::lattice::{lattice_cells, LatticeKind};
use super::{Demand, SetUp};
use crate::error::{Error, Result};
use crate::math::Aabb;
use crate::params::{at_least_one, bad, non_negative, positive_above, RunParameters};
use crate::particles::Particles;
use serde::Deserialize;
use std::path::Path;

/// The background pressure P₀ of the standard vortex (`docs/VALIDATION.md`; Liska & Wendroff 2003).
pub const GRESHO_BACKGROUND_PRESSURE: f64 = 5.0;

/// The azimuthal velocity v_φ(r) of the Gresho–Chan vortex at distance `r` from its axis: 5r for
/// r < 0.2, 2 − 5r for 0.2 ≤ r < 0.4, 0 beyond (Gresho & Chan 1990; Liska & Wendroff 2003).
pub fn gresho_velocity(r: f64) -> f64 {
    if r < 0.2 {
        5.0 * r
    } else if r < 0.4 {
        2.0 - 5.0 * r
    } else {
        0.0
    }
}

/// The pressure P(r) of the Gresho–Chan vortex of background pressure `p0` and density `density`:
/// P₀ + ρ·12.5 r² for r < 0.2, P₀ + ρ(12.5 r² + 4 − 20r + 4 ln(5r)) for 0.2 ≤ r < 0.4,
/// P₀ + ρ(−2 + 4 ln 2) beyond (Liska & Wendroff 2003; the integral of dP/dr = ρ v_φ²/r).
pub fn gresho_pressure(r: f64, p0: f64, density: f64) -> f64 {
    let excess = if r < 0.2 {
        12.5 * r * r
    } else if r < 0.4 {
        12.5 * r * r + 4.0 - 20.0 * r + 4.0 * (5.0 * r).ln()
    } else {
        -2.0 + 4.0 * std::f64::consts::LN_2
    };
    p0 + density * excess
}

/// The vortex: density and background pressure.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Vortex {
    /// Uniform density ρ.
    pub density: f64,
    /// Pressure P₀ on the axis.
    pub background_pressure: f64,
}

/// A Gresho–Chan vortex about the axis through the centre of `bounds` along z: a `kind` lattice of
/// `resolution` unit cells per unit length (⌊L_k · resolution⌉ cells along axis k, at least one),
/// masses scaled to `vortex.density`, v = v_φ(r) φ̂ in the x–y plane, u = P(r)/((γ − 1) ρ)
/// (module docs).
///
/// # Errors
/// [`Error::InvalidParameter`] naming the parameter (`initial.density`,
/// `initial.background_pressure`, `initial.resolution`, `eos.gamma`, `boundary.hi`) when a value is
/// out of range or the vortex (radius 0.4) does not fit inside the box in x and y.
pub fn gresho_vortex(
    kind: LatticeKind,
    resolution: usize,
    bounds: Aabb,
    vortex: &Vortex,
    gamma: f64,
) -> Result<Particles> {
    let bad = |name: &str, message: String| Error::InvalidParameter {
        name: name.into(),
        message,
    };
    if !(vortex.density.is_finite() && vortex.density > 0.0) {
        return Err(bad(
            "initial.density",
            format!("must be a finite number > 0, got {}", vortex.density),
        ));
    }
    if !(vortex.background_pressure.is_finite() && vortex.background_pressure >= 0.0) {
        return Err(bad(
            "initial.background_pressure",
            format!(
                "must be a finite number ≥ 0, got {}",
                vortex.background_pressure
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
    for (k, axis) in ["x", "y"].into_iter().enumerate() {
        if !(extent[k].is_finite() && extent[k] >= 0.8) {
            return Err(bad(
                "boundary.hi",
                format!(
                    "the vortex (radius 0.4) needs a box edge ≥ 0.8 along {axis}, got {}",
                    extent[k]
                ),
            ));
        }
    }
    let cells: [usize; 3] =
        std::array::from_fn(|k| ((extent[k] * resolution as f64).round() as usize).max(1));
    let mut p = lattice_cells(kind, cells, bounds)?;
    for m in p.mass.iter_mut() {
        *m *= vortex.density;
    }
    let centre = [
        0.5 * (bounds.lo[0] + bounds.hi[0]),
        0.5 * (bounds.lo[1] + bounds.hi[1]),
    ];
    let u_per_pressure = 1.0 / ((gamma - 1.0) * vortex.density);
    for i in 0..p.len() {
        let (dx, dy) = (p.position[i][0] - centre[0], p.position[i][1] - centre[1]);
        let r = dx.hypot(dy);
        // φ̂ = (−y, x)/r; v_φ/r is finite at r = 0 (v_φ = 5r there).
        let omega = if r > 0.0 { gresho_velocity(r) / r } else { 5.0 };
        p.velocity[i] = [-omega * dy, omega * dx, 0.0];
        p.internal_energy[i] =
            gresho_pressure(r, vortex.background_pressure, vortex.density) * u_per_pressure;
    }
    Ok(p)
}

/// `kind = "gresho"`: a Gresho–Chan vortex about the z axis through the centre of the boundary box
/// (a thin slab, periodic in every axis); needs an ideal-gas EOS. Defaults: ρ = 1, P₀ = 5 (Liska &
/// Wendroff 2003), simple cubic lattice.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct GreshoSetup {
    /// sc | bcc | fcc | hcp.
    #[serde(default = "sc")]
    pub lattice: LatticeKind,
    /// Lattice cells per unit length.
    pub resolution: usize,
    /// Density ρ.
    #[serde(default = "one")]
    pub density: f64,
    /// Pressure P₀ on the axis.
    #[serde(default = "gresho_background_pressure")]
    pub background_pressure: f64,
}

fn sc() -> LatticeKind {
    LatticeKind::Sc
}
fn gresho_background_pressure() -> f64 {
    GRESHO_BACKGROUND_PRESSURE
}

impl SetUp for GreshoSetup {
    fn validate(&self, run: &RunParameters) -> Result<()> {
        if run.boundary.periodic != [true; 3] {
            return Err(bad(
                "boundary.periodic",
                "a Gresho vortex needs a box periodic in every axis: periodic = [true, true, true]"
                    .into(),
            ));
        }
        run.ideal_gamma("a Gresho vortex")?;
        run.boundary_box("a Gresho vortex")?;
        at_least_one("initial.resolution", self.resolution)?;
        positive_above("initial.density", self.density, 0.0)?;
        non_negative("initial.background_pressure", self.background_pressure)
    }

    fn demand(&self, run: &RunParameters) -> Option<Demand> {
        let extent = run.boundary_box("a Gresho vortex").ok()?.extent();
        Some(Demand::new(
            "initial.resolution",
            self.resolution,
            super::box_lattice_sites(self.lattice, self.resolution, extent),
        ))
    }

    fn build(&self, run: &RunParameters, _base: &Path) -> Result<Particles> {
        let vortex = Vortex {
            density: self.density,
            background_pressure: self.background_pressure,
        };
        gresho_vortex(
            self.lattice,
            self.resolution,
            run.boundary_box("a Gresho vortex")?,
            &vortex,
            run.ideal_gamma("a Gresho vortex")?,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn slab() -> Aabb {
        Aabb {
            lo: [-0.5, -0.5, -0.0625],
            hi: [0.5, 0.5, 0.0625],
        }
    }

    fn vortex() -> Vortex {
        Vortex {
            density: 1.0,
            background_pressure: GRESHO_BACKGROUND_PRESSURE,
        }
    }

    #[test]
    fn pressure_is_continuous_and_balances_rotation() {
        let p = |r: f64| gresho_pressure(r, 5.0, 1.0);
        assert!((p(0.2 - 1e-12) - p(0.2)).abs() < 1e-9);
        assert!((p(0.4 - 1e-12) - p(0.4)).abs() < 1e-9);
        assert!((p(0.4) - (3.0 + 4.0 * 2f64.ln())).abs() < 1e-14);
        // dP/dr = ρ v_φ²/r, by central differences away from the kinks.
        for r in [0.05, 0.15, 0.25, 0.35, 0.45] {
            let e = 1e-6;
            let slope = (p(r + e) - p(r - e)) / (2.0 * e);
            let want = gresho_velocity(r).powi(2) / r;
            assert!((slope - want).abs() < 1e-6, "r = {r}: {slope} vs {want}");
        }
        // ρ scales the excess over P₀.
        assert!((gresho_pressure(0.3, 5.0, 2.0) - 5.0 - 2.0 * (p(0.3) - 5.0)).abs() < 1e-14);
    }

    #[test]
    fn particles_follow_the_profile() {
        for kind in [LatticeKind::Sc, LatticeKind::Fcc] {
            let p = gresho_vortex(kind, 16, slab(), &vortex(), 5.0 / 3.0).unwrap();
            assert_eq!(p.len(), kind.basis_size() * 16 * 16 * 2);
            let mass: f64 = p.mass.iter().sum();
            assert!((mass - 0.125).abs() < 1e-14);
            let mut momentum = [0.0; 2];
            for i in 0..p.len() {
                let [x, y, _] = p.position[i];
                let r = x.hypot(y);
                let v = p.velocity[i];
                assert_eq!(v[2], 0.0);
                assert!(((-y * v[0] + x * v[1]) / r - gresho_velocity(r)).abs() < 1e-14);
                assert!((x * v[0] + y * v[1]).abs() < 1e-14);
                assert!((p.internal_energy[i] - gresho_pressure(r, 5.0, 1.0) * 1.5).abs() < 1e-13);
                momentum[0] += p.mass[i] * v[0];
                momentum[1] += p.mass[i] * v[1];
            }
            // The lattice is symmetric about the axis, so the momentum is zero to round-off.
            assert!(
                momentum.iter().all(|q| q.abs() < 1e-15),
                "{kind:?}: {momentum:?}"
            );
        }
    }

    #[test]
    fn bad_values_name_the_parameter() {
        let name = |r: Result<Particles>| match r {
            Err(Error::InvalidParameter { name, .. }) => name,
            other => panic!("{other:?}"),
        };
        let v = vortex();
        let run = |v: Vortex| gresho_vortex(LatticeKind::Sc, 8, slab(), &v, 5.0 / 3.0);
        assert_eq!(name(run(Vortex { density: 0.0, ..v })), "initial.density");
        assert_eq!(
            name(run(Vortex {
                background_pressure: -1.0,
                ..v
            })),
            "initial.background_pressure"
        );
        assert_eq!(
            name(gresho_vortex(LatticeKind::Sc, 0, slab(), &v, 5.0 / 3.0)),
            "initial.resolution"
        );
        assert_eq!(
            name(gresho_vortex(LatticeKind::Sc, 8, slab(), &v, 1.0)),
            "eos.gamma"
        );
        let small = Aabb {
            lo: [-0.3, -0.5, -0.1],
            hi: [0.3, 0.5, 0.1],
        };
        assert_eq!(
            name(gresho_vortex(LatticeKind::Sc, 8, small, &v, 5.0 / 3.0)),
            "boundary.hi"
        );
    }
}
