//! Shock-tube initial conditions: two uniform states on either side of a plane x = x₀, each an
//! fcc lattice, with equal particle masses (so the denser side has the finer lattice), filling a
//! box that is periodic in every axis (so the tube has a second, mirror interface at the x-ends,
//! far from the region measured; see `examples/sod/README.md`).
//!
//! The Sod (1978, JCP 27, 1) problem: ρ = 1, P = 1 on the left, ρ = 0.125, P = 0.1 on the right,
//! at rest, γ = 1.4; exact solution in `docs/VALIDATION.md`.

use super::lattice::one;
use super::lattice::{lattice_cells, LatticeKind};
use super::{Demand, SetUp};
use crate::error::{Error, Result};
use crate::math::Aabb;
use crate::params::{bad, RunParameters};
use crate::particles::Particles;
use serde::Deserialize;
use std::path::Path;

/// One side of the tube.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TubeState {
    /// Density.
    pub density: f64,
    /// Pressure.
    pub pressure: f64,
    /// Velocity along x.
    pub velocity: f64,
}

/// Particles for a shock tube in `bounds` with the interface at x = `interface`: fcc lattices of
/// `resolution` cells per unit length on the left (denser side must be the left one for equal
/// masses with an integer spacing ratio: the right lattice has `(ρ_R/ρ_L)^{1/3}` times as many
/// cells per length, which must come out an integer divisor — 1/2 for Sod's ratio 1/8), with
/// u = P / ((γ − 1) ρ).
///
/// Errors (naming the parameter): a non-positive state, an interface outside the box, a density
/// ratio whose cube root is not 1/k for an integer k, or cell counts that do not divide evenly.
pub fn shock_tube(
    bounds: Aabb,
    interface: f64,
    left: TubeState,
    right: TubeState,
    resolution: usize,
    gamma: f64,
) -> Result<Particles> {
    let bad = |name: &str, message: String| Error::InvalidParameter {
        name: name.into(),
        message,
    };
    for (name, s) in [("initial.left", left), ("initial.right", right)] {
        if !(s.density.is_finite()
            && s.density > 0.0
            && s.pressure.is_finite()
            && s.pressure >= 0.0
            && s.velocity.is_finite())
        {
            return Err(bad(
                name,
                format!(
                    "density must be > 0 and pressure ≥ 0, finite (got ρ = {}, P = {})",
                    s.density, s.pressure
                ),
            ));
        }
    }
    if !(gamma.is_finite() && gamma > 1.0) {
        return Err(bad("eos.gamma", format!("must be > 1, got {gamma}")));
    }
    if !(interface > bounds.lo[0] && interface < bounds.hi[0]) {
        return Err(bad(
            "initial.interface",
            format!(
                "{interface} is not inside the box along x ({} .. {})",
                bounds.lo[0], bounds.hi[0]
            ),
        ));
    }
    if resolution == 0 {
        return Err(bad("initial.resolution", "must be at least 1".into()));
    }
    let ratio = (left.density / right.density).cbrt();
    let k = ratio.round();
    if !(k >= 1.0 && (ratio - k).abs() < 1e-9 * k) {
        return Err(bad("initial.right", format!("the density ratio ρ_L/ρ_R = {} must be the cube of an integer (1, 8, 27, …) for equal masses on lattices", left.density / right.density)));
    }
    let k = k as usize;
    let e = bounds.extent();
    let cells = |len: f64| (len * resolution as f64).round() as usize;
    let left_cells = [cells(interface - bounds.lo[0]), cells(e[1]), cells(e[2])];
    let right_cells_fine = [cells(bounds.hi[0] - interface), cells(e[1]), cells(e[2])];
    if right_cells_fine
        .iter()
        .chain(left_cells.iter())
        .any(|&c| c == 0 || c % k != 0)
    {
        return Err(bad("initial.resolution", format!("cells per side {left_cells:?} / {right_cells_fine:?} must be non-zero multiples of {k}; adjust the resolution or the box")));
    }
    let right_cells = right_cells_fine.map(|c| c / k);
    let lb = Aabb {
        lo: bounds.lo,
        hi: [interface, bounds.hi[1], bounds.hi[2]],
    };
    let rb = Aabb {
        lo: [interface, bounds.lo[1], bounds.lo[2]],
        hi: bounds.hi,
    };
    let mut l = lattice_cells(LatticeKind::Fcc, left_cells, lb)?;
    let mut r = lattice_cells(LatticeKind::Fcc, right_cells, rb)?;
    for (p, s) in [(&mut l, left), (&mut r, right)] {
        for m in p.mass.iter_mut() {
            *m *= s.density;
        }
        p.internal_energy
            .fill(s.pressure / ((gamma - 1.0) * s.density));
        for v in p.velocity.iter_mut() {
            v[0] = s.velocity;
        }
    }
    let mut p = l;
    p.append(r);
    Ok(p)
}

/// `kind = "shock-tube"`: a shock tube filling the boundary box (periodic in every axis); needs an
/// ideal-gas EOS. Defaults: Sod (1978).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ShockTubeSetup {
    /// Interface position x₀.
    #[serde(default = "half")]
    pub interface: f64,
    /// fcc cells per unit length on the left.
    pub resolution: usize,
    /// Left density.
    #[serde(default = "one")]
    pub rho_left: f64,
    /// Left pressure.
    #[serde(default = "one")]
    pub p_left: f64,
    /// Right density.
    #[serde(default = "sod_rho_right")]
    pub rho_right: f64,
    /// Right pressure.
    #[serde(default = "sod_p_right")]
    pub p_right: f64,
}

fn half() -> f64 {
    0.5
}
fn sod_rho_right() -> f64 {
    0.125
}
fn sod_p_right() -> f64 {
    0.1
}

impl SetUp for ShockTubeSetup {
    fn validate(&self, run: &RunParameters) -> Result<()> {
        if run.boundary.periodic != [true; 3] {
            return Err(bad(
                "boundary.periodic",
                "a shock tube needs a box periodic in every axis: periodic = [true, true, true]"
                    .into(),
            ));
        }
        run.ideal_gamma("a shock tube")?;
        run.boundary_box("a shock tube")?;
        Ok(())
    }

    fn demand(&self, run: &RunParameters) -> Option<Demand> {
        // The left state's fcc cells over the whole box bound both sides (the right is coarser).
        let extent = run.boundary_box("a shock tube").ok()?.extent();
        Some(Demand::new(
            "initial.resolution",
            self.resolution,
            super::box_lattice_sites(LatticeKind::Fcc, self.resolution, extent),
        ))
    }

    fn build(&self, run: &RunParameters, _base: &Path) -> Result<Particles> {
        let side = |density, pressure| TubeState {
            density,
            pressure,
            velocity: 0.0,
        };
        shock_tube(
            run.boundary_box("a shock tube")?,
            self.interface,
            side(self.rho_left, self.p_left),
            side(self.rho_right, self.p_right),
            self.resolution,
            run.ideal_gamma("a shock tube")?,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sod_masses_equal_and_states_right() {
        let b = Aabb {
            lo: [-0.5, 0.0, 0.0],
            hi: [1.5, 0.25, 0.25],
        };
        let l = TubeState {
            density: 1.0,
            pressure: 1.0,
            velocity: 0.0,
        };
        let r = TubeState {
            density: 0.125,
            pressure: 0.1,
            velocity: 0.0,
        };
        let p = shock_tube(b, 0.5, l, r, 16, 1.4).unwrap();
        // Left: 4 · 16 · 4 · 4 sites, right: 4 · 8 · 2 · 2.
        assert_eq!(p.len(), 4 * 16 * 4 * 4 + 4 * 8 * 2 * 2);
        let m0 = p.mass[0];
        assert!(p.mass.iter().all(|&m| (m - m0).abs() <= 1e-15 * m0));
        // Mass on each side = ρ V.
        let ml: f64 = p
            .position
            .iter()
            .zip(&p.mass)
            .filter(|(x, _)| x[0] < 0.5)
            .map(|(_, m)| m)
            .sum();
        assert!((ml - 1.0 * 0.0625).abs() < 1e-14);
        for (x, u) in p.position.iter().zip(&p.internal_energy) {
            let want = if x[0] < 0.5 { 2.5 } else { 0.1 / (0.4 * 0.125) };
            assert!((u - want).abs() < 1e-14);
        }
        assert!(shock_tube(b, 0.5, l, TubeState { density: 0.2, ..r }, 16, 1.4).is_err());
        assert!(shock_tube(b, 0.5, l, r, 15, 1.4).is_err());
    }
}
