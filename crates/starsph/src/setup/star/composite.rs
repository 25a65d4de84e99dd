//! A composite polytrope: a core of index n_c inside an envelope of index n_e, with a jump in
//! density at the interface — a giant-like test star with a dense core (Chandrasekhar 1939,
//! *An Introduction to the Study of Stellar Structure*, ch. IV, composite configurations;
//! Eggleton, Faulkner & Cannon 1998, MNRAS 298, 831, for composite polytropes as models of red
//! giants).
//!
//! ## Model
//! In units of the core (G = 1, ρ_c = 1, length α = 1, so K_c = 4π/(n_c + 1)):
//! - **core**, r ≤ r_i: the Lane–Emden solution of index n_c ([`LaneEmden`]) from the centre to
//!   the first tabulated point where θ ≤ θ_i (`interface_theta`), r = ξ, ρ = θ^{n_c},
//!   P = K_c θ^{n_c + 1}, m = 4π (−ξ² θ′);
//! - **interface**: P and m continuous, ρ divided by λ = `density_jump` ≥ 1 (for an ideal gas at
//!   continuous P and T, λ = μ_core/μ_envelope);
//! - **envelope**, r ≥ r_i: P = K_e ρ^{1 + 1/n_e} with K_e fixed by P_i and ρ_i/λ; with
//!   ρ = (ρ_i/λ) φ^{n_e}, P = P_i φ^{n_e + 1}, hydrostatic equilibrium dP/dr = −G m ρ / r² and
//!   dm/dr = 4π r² ρ become
//!   dφ/dr = −G m ρ_i / (λ P_i (n_e + 1) r²),  dm/dr = 4π r² (ρ_i/λ) φ^{n_e},
//!   integrated by classical RK4 in steps of Δ ln r = [`ENVELOPE_STEP`] from φ = 1 at r_i to the
//!   surface φ = 0 (the last step's end found by linear interpolation of φ).
//!
//! The table is then scaled homologously to the requested mass and radius
//! ([`StellarProfile::scaled`]). The density jump is held by two rows a relative distance
//! [`JUMP_WIDTH`] apart (the table is linear in ρ between rows); every other row satisfies
//! dP/dr = −G m ρ / r² to the accuracy of the integrations (tested).
//!
//! With n_c = 3, n_e = 1.5, θ_i = 0.2 and λ = 5 ([`CompositePolytrope::giant`]) about a fifth of
//! the mass lies within 5 % of the radius, and the central density is about 2·10⁴ times the mean:
//! scaled to 1.5 M☉ and 30 R☉ ([`GIANT_MASS`], [`GIANT_RADIUS`]), a red-giant-like star
//! (`examples/giant/giant.txt`).

use super::lane_emden::LaneEmden;
use super::profile::StellarProfile;
use crate::error::{Error, Result};
use std::f64::consts::PI;

/// Step Δ ln r of the envelope's RK4 integration.
pub const ENVELOPE_STEP: f64 = 4e-3;

/// At most this many rows of the core's Lane–Emden table are kept (evenly spaced in index).
pub const CORE_ROWS: usize = 400;

/// The relative width r_i · `JUMP_WIDTH` over which the table holds the density jump.
pub const JUMP_WIDTH: f64 = 1e-7;

/// The mass of the example giant, M☉.
pub const GIANT_MASS: f64 = 1.5;

/// The radius of the example giant, R☉.
pub const GIANT_RADIUS: f64 = 30.0;

/// The envelope integration gives up beyond this many steps (an envelope that does not reach
/// φ = 0 within r_i · e^{ENVELOPE_STEP · MAX_ENVELOPE_STEPS}, about 10¹⁷ r_i).
const MAX_ENVELOPE_STEPS: usize = 10_000;

/// The parameters of a composite polytrope (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CompositePolytrope {
    /// Index n_c of the core (0 < n_c < 5).
    pub core_index: f64,
    /// Index n_e of the envelope (0 < n_e < 5).
    pub envelope_index: f64,
    /// θ at the interface (0 < θ_i < 1): the core ends where its Lane–Emden θ first falls to it.
    pub interface_theta: f64,
    /// ρ_core/ρ_envelope at the interface, λ ≥ 1.
    pub density_jump: f64,
    /// Total mass.
    pub mass: f64,
    /// Outer radius.
    pub radius: f64,
}

impl CompositePolytrope {
    /// The example giant: n_c = 3, n_e = 1.5, θ_i = 0.2, λ = 5, [`GIANT_MASS`], [`GIANT_RADIUS`].
    pub fn giant() -> Self {
        CompositePolytrope {
            core_index: 3.0,
            envelope_index: 1.5,
            interface_theta: 0.2,
            density_jump: 5.0,
            mass: GIANT_MASS,
            radius: GIANT_RADIUS,
        }
    }

    /// Checks every value; the error names the field (`core_index`, `envelope_index`,
    /// `interface_theta`, `density_jump`, `mass`, `radius`).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming the field.
    pub fn validate(&self) -> Result<()> {
        let bad = |name: &str, message: String| {
            Err(Error::InvalidParameter {
                name: name.into(),
                message,
            })
        };
        for (name, n) in [
            ("core_index", self.core_index),
            ("envelope_index", self.envelope_index),
        ] {
            if !(n.is_finite() && n > 0.0 && n < 5.0) {
                return bad(
                    name,
                    format!("{n}: a polytropic index must satisfy 0 < n < 5"),
                );
            }
        }
        let t = self.interface_theta;
        if !(t.is_finite() && t > 0.0 && t < 1.0) {
            return bad("interface_theta", format!("{t}: must satisfy 0 < θ_i < 1"));
        }
        let l = self.density_jump;
        if !(l.is_finite() && l >= 1.0) {
            return bad("density_jump", format!("{l}: must be finite and ≥ 1"));
        }
        super::profile::check_positive("mass", self.mass)?;
        super::profile::check_positive("radius", self.radius)
    }

    /// The profile (see the module docs), scaled to [`mass`](Self::mass) and
    /// [`radius`](Self::radius).
    ///
    /// # Errors
    /// Those of [`validate`](Self::validate); [`Error::InvalidParameter`] naming
    /// `interface_theta` when the core's table has no point inside the star at that θ, or
    /// `envelope_index` when the envelope does not reach its surface.
    pub fn profile(&self) -> Result<StellarProfile> {
        self.validate()?;
        let (nc, ne, lambda) = (self.core_index, self.envelope_index, self.density_jump);
        let le = LaneEmden::solve(nc)?;
        let (xi, theta, dtheta) = (le.xi(), le.theta(), le.dtheta());
        // The interface: the first tabulated point with θ ≤ θ_i (never the surface row).
        let Some(interface) = theta
            .iter()
            .position(|&t| t <= self.interface_theta)
            .filter(|&i| i > 0 && i + 1 < theta.len())
        else {
            return Err(Error::InvalidParameter {
                name: "interface_theta".into(),
                message: format!(
                    "{}: the core's Lane–Emden table has no interior point with θ ≤ θ_i",
                    self.interface_theta
                ),
            });
        };
        let kc = 4.0 * PI / (nc + 1.0);
        let (mut r, mut rho, mut p, mut m) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        // Core rows, evenly spaced in index (the interface row always kept).
        let stride = interface.div_ceil(CORE_ROWS).max(1);
        let mut push_core = |i: usize| {
            let t = theta[i].max(0.0);
            r.push(xi[i]);
            rho.push(t.powf(nc));
            p.push(kc * t.powf(nc + 1.0));
            let mass = 4.0 * PI * (-xi[i] * xi[i] * dtheta[i]);
            m.push(if mass > 0.0 { mass } else { 0.0 });
        };
        let mut i = 0;
        while i < interface {
            push_core(i);
            i += stride;
        }
        push_core(interface);
        let (ri, rho_i, pi, mi) = (
            xi[interface],
            rho[rho.len() - 1],
            p[p.len() - 1],
            m[m.len() - 1],
        );
        let rho_e = rho_i / lambda;
        // Envelope: y = (φ, m) against r.
        let rhs = |r: f64, phi: f64, m: f64| -> (f64, f64) {
            (
                -m * rho_e / (pi * (ne + 1.0) * r * r),
                4.0 * PI * r * r * rho_e * phi.max(0.0).powf(ne),
            )
        };
        let push_envelope = |r_: &mut Vec<f64>,
                             rho_: &mut Vec<f64>,
                             p_: &mut Vec<f64>,
                             m_: &mut Vec<f64>,
                             x: f64,
                             phi: f64,
                             mass: f64| {
            let phi = phi.max(0.0);
            r_.push(x);
            rho_.push(rho_e * phi.powf(ne));
            p_.push(pi * phi.powf(ne + 1.0));
            m_.push(mass);
        };
        let (mut x, mut phi, mut mass) = (ri * (1.0 + JUMP_WIDTH), 1.0, mi);
        push_envelope(&mut r, &mut rho, &mut p, &mut m, x, phi, mass);
        let mut reached = false;
        for _ in 0..MAX_ENVELOPE_STEPS {
            let h = x * ENVELOPE_STEP;
            let (k1a, k1b) = rhs(x, phi, mass);
            let (k2a, k2b) = rhs(x + 0.5 * h, phi + 0.5 * h * k1a, mass + 0.5 * h * k1b);
            let (k3a, k3b) = rhs(x + 0.5 * h, phi + 0.5 * h * k2a, mass + 0.5 * h * k2b);
            let (k4a, k4b) = rhs(x + h, phi + h * k3a, mass + h * k3b);
            let phi_new = phi + h / 6.0 * (k1a + 2.0 * k2a + 2.0 * k3a + k4a);
            let mass_new = mass + h / 6.0 * (k1b + 2.0 * k2b + 2.0 * k3b + k4b);
            if phi_new <= 0.0 {
                // The surface: φ linear over the last step.
                let f = phi / (phi - phi_new);
                let surface = x + f * h;
                let m_surface = mass + f * (mass_new - mass);
                push_envelope(&mut r, &mut rho, &mut p, &mut m, surface, 0.0, m_surface);
                reached = true;
                break;
            }
            x += h;
            phi = phi_new;
            mass = mass_new;
            push_envelope(&mut r, &mut rho, &mut p, &mut m, x, phi, mass);
        }
        if !reached {
            return Err(Error::InvalidParameter {
                name: "envelope_index".into(),
                message: format!(
                    "the envelope of index {ne} does not reach its surface within {MAX_ENVELOPE_STEPS} steps"
                ),
            });
        }
        StellarProfile::from_columns(r, rho, p, Some(m))?.scaled(self.mass, self.radius)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// dP/dr = −G m ρ / r² on every row away from the jump and the surface (three-point
    /// derivative on the uneven grid), P and m continuous, the jump λ, a dense core.
    #[test]
    fn the_giant_is_in_hydrostatic_equilibrium_with_a_dense_core() {
        let spec = CompositePolytrope::giant();
        let prof = spec.profile().unwrap();
        assert_eq!(prof.total_mass(), GIANT_MASS);
        assert_eq!(prof.radius(), GIANT_RADIUS);
        let (r, pr, rho, m) = (
            prof.radii(),
            prof.pressures(),
            prof.densities(),
            prof.masses(),
        );
        let jump = (1..r.len()).find(|&i| rho[i] < 0.5 * rho[i - 1]).unwrap();
        assert!((rho[jump - 1] / rho[jump] / spec.density_jump - 1.0).abs() < 1e-12);
        assert!((pr[jump - 1] / pr[jump] - 1.0).abs() < 1e-12);
        assert_eq!(m[jump - 1], m[jump]);
        let (ri, mi) = (r[jump], m[jump]);
        assert!(
            ri < 0.06 * GIANT_RADIUS && mi > 0.15 * GIANT_MASS,
            "r_i = {ri}, m_i = {mi}"
        );
        let mean = GIANT_MASS / (4.0 / 3.0 * PI * GIANT_RADIUS.powi(3));
        assert!(rho[0] > 1e4 * mean, "ρ_c/ρ̄ = {}", rho[0] / mean);
        // Equilibrium, relative to the largest gravity term ρ G m / r².
        let scale = (1..r.len())
            .map(|i| m[i] * rho[i] / (r[i] * r[i]))
            .fold(0.0f64, f64::max);
        let mut worst = 0.0f64;
        for i in 1..r.len() - 1 {
            if i + 1 == jump || i == jump {
                continue;
            }
            let (h1, h2) = (r[i] - r[i - 1], r[i + 1] - r[i]);
            let dpdr = (h1 * h1 * pr[i + 1] - h2 * h2 * pr[i - 1] + (h2 * h2 - h1 * h1) * pr[i])
                / (h1 * h2 * (h1 + h2));
            let g = m[i] * rho[i] / (r[i] * r[i]);
            worst = worst.max((dpdr + g).abs() / scale);
        }
        assert!(
            worst < 1e-4,
            "worst |dP/dr + Gmρ/r²| = {worst:e} of the largest ρGm/r²"
        );
        // Σ 4πr²ρ dr reproduces the mass column (ρ and m consistent).
        let integrated = StellarProfile::from_columns(r.to_vec(), rho.to_vec(), pr.to_vec(), None)
            .unwrap()
            .total_mass();
        assert!((integrated / GIANT_MASS - 1.0).abs() < 1e-3, "{integrated}");
    }

    #[test]
    fn bad_parameters_name_the_field() {
        let base = CompositePolytrope::giant();
        let cases = [
            (
                CompositePolytrope {
                    core_index: 5.0,
                    ..base
                },
                "core_index",
            ),
            (
                CompositePolytrope {
                    envelope_index: 0.0,
                    ..base
                },
                "envelope_index",
            ),
            (
                CompositePolytrope {
                    interface_theta: 1.0,
                    ..base
                },
                "interface_theta",
            ),
            (
                CompositePolytrope {
                    density_jump: 0.5,
                    ..base
                },
                "density_jump",
            ),
            (CompositePolytrope { mass: -1.0, ..base }, "mass"),
            (
                CompositePolytrope {
                    radius: f64::NAN,
                    ..base
                },
                "radius",
            ),
        ];
        for (spec, key) in cases {
            match spec.profile() {
                Err(Error::InvalidParameter { name, .. }) => assert_eq!(name, key),
                other => panic!("{key}: {other:?}"),
            }
        }
    }
}
