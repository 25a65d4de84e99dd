//! Hydrodynamic accelerations and internal-energy rates: the symmetric SPH equations of
//! Rasio & Shapiro (1992) as StarSmasher evaluates them, with the artificial viscosity of
//! Monaghan (1992) and the switch of Balsara (1995).
//!
//! # Equations
//! With the symmetrised kernel of the density, W̄_ij = ½ [W(r_ij, h_i) + W(r_ij, h_j)], whose gradient
//! is
//!
//! (H1) ∇_i W̄_ij = ½ [W'(r_ij, h_i) + W'(r_ij, h_j)] x_ij / r_ij,   W'(r, h) = w'(r/h) / h⁴,
//!
//! the momentum and energy equations are (Rasio & Shapiro 1992; Monaghan 1992, the symmetric form):
//!
//! (H2) dv_i/dt = − Σ_j m_j (P_i/ρ_i² + P_j/ρ_j² + Π_ij) ∇_i W̄_ij,
//!
//! (H3) du_i/dt = ½ Σ_j m_j (P_i/ρ_i² + P_j/ρ_j² + Π_ij) v_ij · ∇_i W̄_ij.
//!
//! (H3) is the symmetric energy equation; the default is the *own-pressure* form, in which each
//! particle is heated by its own pressure and half the viscous work (Monaghan 1992, eq. 2.23 with
//! eq. 4.1; StarSmasher's form):
//!
//! (H3') du_i/dt = Σ_j m_j (P_i/ρ_i² + ½ Π_ij) v_ij · ∇_i W̄_ij.
//!
//! Both conserve Σ m_i (½ v_i² + u_i) exactly (summed over the pairs, the P_j term of (H3) and the
//! P_i term of (H3') give the same total), but only (H3') keeps cold gas cold: with Π = 0 it is
//! du_i/dt = −(P_i/ρ_i) (∇·v)_i, proportional to u_i, so u cannot cross zero, while in (H3) a
//! cold particle beside hot ones is cooled by their pressure (the u ≥ 0 floor then acts).
//!
//! # The grad-h formulation
//! With [`Formulation::GradH`] the density is the gather sum ρ_i = Σ_j m_j W(r_ij, h_i) with
//! h_i = η (m_i/ρ_i)^{1/3} solved together ([`crate::gradh`]); the equations of motion follow
//! from the Lagrangian (Springel & Hernquist 2002, eqs. 11–12; Monaghan 2002; Price 2012, eqs.
//! 35–39), each pressure term with the particle's own kernel gradient:
//!
//! (G1) dv_i/dt = − Σ_j m_j [A_i ∇_i W_ij(h_i) + A_j ∇_i W_ij(h_j) + Π_ij ∇_i W̄_ij],
//!      A_i = P_i/(Ω_i ρ_i²) + G ζ_i/(2 Ω_i),
//!
//! (G2) du_i/dt = Σ_j m_j [P_i/(Ω_i ρ_i²) ∇_i W_ij(h_i) + ½ Π_ij ∇_i W̄_ij] · v_ij,
//!
//! with Ω_i = 1 − (∂h_i/∂ρ_i) Σ_j m_j ∂W_ij(h_i)/∂h_i and, with self-gravity softened by the same
//! kernel and h, ζ_i = (∂h_i/∂ρ_i) Σ_{j≠i} m_j ∂φ_ij(h_i)/∂h_i (Price & Monaghan 2007, eqs. 24–26):
//! the ζ terms are the part of the softened gravitational force that comes from h changing with
//! the positions, without which gravity and hydrodynamics do not conserve energy together. The
//! symmetric energy equation (½ Σ_j m_j (P_i/(Ω_i ρ_i²) ∇_i W_ij(h_i) + P_j/(Ω_j ρ_j²) ∇_i W_ij(h_j)
//! + Π_ij ∇_i W̄_ij) · v_ij) is kept as an option there too.
//!
//! The artificial viscosity is that of Monaghan (1992), eqs. (4.1)–(4.2), times the Balsara (1995)
//! switch:
//!
//! (H4) μ_ij = h̄_ij v_ij·x_ij / (r_ij² + η² h̄_ij²) if v_ij·x_ij < 0, else 0,
//!      Π_ij = ½ (f_i + f_j) (−α c̄_ij μ_ij + β μ_ij²) / ρ̄_ij,
//!
//! (H5) f_i = |∇·v|_i / (|∇·v|_i + |∇×v|_i + 10⁻⁴ c_i/h_i)   (Balsara 1995),
//!
//! with the velocity derivatives estimated as (Monaghan 1992; Balsara 1995)
//!
//! (H6) (∇·v)_i = −(1/ρ_i) Σ_j m_j v_ij · ∇_i W̄_ij,   (∇×v)_i = (1/ρ_i) Σ_j m_j v_ij × ∇_i W̄_ij.
//!
//! The time-step signal speed is that of Monaghan (1997) in the form of Springel (2005, GADGET-2),
//! maximised over the pairs of each particle (i itself included, so that v_sig,i ≥ 2 c_i):
//!
//! (H7) v_sig,ij = c_i + c_j − 3 w_ij,   w_ij = min(0, v_ij·x_ij / r_ij),
//!
//! for a Courant step dt_i = C h_i / v_sig,i. It is computed whether or not the viscosity is on.
//!
//! # Conservation
//! Every factor of the pair term in (H2)–(H3) is symmetric in i and j and is computed with the same
//! operand order from either side (a + b and a · b commute exactly in IEEE arithmetic; x_ij and v_ij
//! change sign exactly, so their products do not), while x_ij is antisymmetric. So the (i, j) and
//! (j, i) terms of (H2) are exact negatives before the masses multiply them: Σ m_i a_i = 0, and,
//! because they act along x_ij, Σ m_i x_i × a_i = 0, both to round-off. The work terms of (H3) make
//! Σ m_i (v_i · a_i + du_i/dt) = 0 to round-off, with or without viscosity (the viscosity moves
//! kinetic energy into heat, never creating or destroying energy).
//!
//! # Implementations
//! The module is split by concern: `pair` (the pure pair functions and their equations), `loops`
//! (the production passes, on the symmetric pair loop of [`pairs`](crate::pairs)) and `reference`
//! (the O(N²) references); everything public is re-exported here.
//!
//! - [`force_pair`], [`force_pair_grad_h`] and [`velocity_gradient_pair`]: the pure pair terms (as SWIFT's
//!   `runner_iact_force`), used by every loop below;
//! - [`hydro_forces`] and [`velocity_gradients`]: the production loops. Each particle's sum is a
//!   gather over every j with r_ij < 2 max(h_i, h_j), with the pair terms evaluated as above; tree
//!   leaves run in parallel, each writing only its own particles, and every sum runs over the
//!   candidates in tree order with a fixed split into lanes, so the result is bit-identical for any
//!   number of threads (as [`density`](crate::density::density)). Each leaf drops the candidates
//!   beyond every support of its particles and keeps the others in their lanes, which leaves every
//!   sum's bits unchanged with about half the pairs to evaluate;
//! - [`density_and_velocity_gradients`]: the density of [`density`](crate::density::density) and
//!   (H6) in one walk over the pairs ((H6) divides by ρ_i only, so its sums are taken beside ρ_i
//!   and divided by it at the end), bit-identical to the two separate passes;
//! - [`hydro_forces_in`], [`velocity_gradients_in`], [`density_and_velocity_gradients_in`]: the
//!   same passes with their tree-order columns and outputs in a reusable
//!   [`Workspace`](crate::pairs::Workspace) (no N-sized allocation when it is reused);
//! - [`hydro_forces_brute_force`] and [`velocity_gradients_brute_force`]: serial O(N²) references.
//!
//! # Symbols
//! | symbol | meaning |
//! |---|---|
//! | x_ij = x_i − x_j, r_ij = \|x_ij\| | separation (`dx` in code, `r2` = r_ij²) |
//! | v_ij = v_i − v_j | relative velocity (`dv`) |
//! | m, h, ρ, P, c, u | mass, smoothing length, density, pressure, sound speed, specific internal energy |
//! | h̄_ij, c̄_ij, ρ̄_ij | pair means ½ (h_i + h_j), ½ (c_i + c_j), ½ (ρ_i + ρ_j) |
//! | α, β, η² | viscosity coefficients (1, 2 by default as in StarSmasher) and η² = 0.01 ([`ETA2`]) |
//! | f_i | Balsara factor; 1 where the switch is not used |
//! | F_ij | the pair factor (P_i/ρ_i² + P_j/ρ_j² + Π_ij) · ½ [W'(r, h_i) + W'(r, h_j)] / r |
//!
//! References: Rasio & Shapiro (1992, ApJ 401, 226); Monaghan (1992, ARA&A 30, 543);
//! Balsara (1995, J. Comput. Phys. 121, 357); Monaghan (1997, J. Comput. Phys. 136, 298);
//! Springel (2005, MNRAS 364, 1105); Price (2012, J. Comput. Phys. 231, 759);
//! Schaller et al. (2016, Proc. PASC '16, SWIFT) for the pair-function structure.
//!
//! Dependencies: [`error`](crate::error), [`math`](crate::math), [`kernel`](crate::kernel),
//! [`tree`](crate::tree), [`pairs`](crate::pairs), [`density`](crate::density) (its pair term).

mod loops;
mod pair;
mod reference;

pub use loops::{
    density_and_velocity_gradients, density_and_velocity_gradients_in, hydro_forces,
    hydro_forces_in, velocity_gradients, velocity_gradients_in,
};
pub use pair::{
    balsara_factors, balsara_switch, force_pair, force_pair_grad_h, velocity_gradient_pair,
    ForcePair, ForceSide,
};
pub use reference::{hydro_forces_brute_force, velocity_gradients_brute_force};

use crate::error::{check_lengths, Error, Result};
use crate::math::Vec3;
use std::fmt;
use std::str::FromStr;

/// How density, smoothing lengths and forces are formed (module docs).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Formulation {
    /// StarCrash's (Rasio & Shapiro 1992): h_i for exactly N_N neighbours (or the StarCrash
    /// update), the symmetrised kernel W̄ in density and forces, (H1)–(H3).
    #[default]
    GatherScatter,
    /// The variational form (Springel & Hernquist 2002; Price & Monaghan 2007): h_i = η (m_i/ρ_i)^{1/3},
    /// Ω and ζ terms, (G1)–(G2).
    GradH,
}

impl Formulation {
    /// The names accepted by [`FromStr`] (and written by [`Display`](fmt::Display)).
    pub const NAMES: [&'static str; 2] = ["gather-scatter", "grad-h"];
}

impl fmt::Display for Formulation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Formulation::GatherScatter => "gather-scatter",
            Formulation::GradH => "grad-h",
        })
    }
}

impl FromStr for Formulation {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "gather-scatter" => Ok(Formulation::GatherScatter),
            "grad-h" => Ok(Formulation::GradH),
            _ => Err(Error::InvalidParameter {
                name: "formulation".into(),
                message: format!("unknown formulation {s:?} (use gather-scatter or grad-h)"),
            }),
        }
    }
}

/// Which particle's pressure heats it (module docs).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum EnergyEquation {
    /// (H3') / (G2): each particle by its own pressure and half the viscous work; keeps cold gas
    /// cold.
    #[default]
    OwnPressure,
    /// (H3): the pair's work shared equally.
    Symmetric,
}

impl fmt::Display for EnergyEquation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            EnergyEquation::OwnPressure => "own-pressure",
            EnergyEquation::Symmetric => "symmetric",
        })
    }
}

impl FromStr for EnergyEquation {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "own-pressure" => Ok(EnergyEquation::OwnPressure),
            "symmetric" => Ok(EnergyEquation::Symmetric),
            _ => Err(Error::InvalidParameter {
                name: "energy_equation".into(),
                message: format!("unknown energy equation {s:?} (use own-pressure or symmetric)"),
            }),
        }
    }
}

/// The per-particle terms of the grad-h forces (G1)–(G2), in the particle order of the
/// [`HydroInput`] they belong to ([`crate::gradh`] computes them).
#[derive(Clone, Copy, Debug)]
pub struct GradHTerms<'a> {
    /// Ω_i (> 0).
    pub omega: &'a [f64],
    /// G ζ_i / 2 (zeros, or an empty slice, without self-gravity).
    pub gravity: &'a [f64],
}

/// η² of the viscosity denominator r² + η² h̄² (Monaghan 1992, eq. 4.2): keeps μ finite as r → 0.
pub const ETA2: f64 = 0.01;

/// The 10⁻⁴ of the Balsara (1995) denominator, in units of c_i / h_i: keeps f_i finite where the
/// flow has neither divergence nor curl.
pub const BALSARA_EPSILON: f64 = 1e-4;

/// The artificial viscosity of (H4).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Viscosity {
    /// No artificial viscosity: Π_ij = 0.
    Off,
    /// Monaghan (1992, eqs. 4.1–4.2) with coefficients α (linear) and β (quadratic); the Balsara
    /// factors of the input are ignored (f_i = 1).
    Monaghan {
        /// Linear coefficient α.
        alpha: f64,
        /// Quadratic (von Neumann–Richtmyer) coefficient β.
        beta: f64,
    },
    /// Monaghan (1992) times the Balsara (1995) factor ½ (f_i + f_j) of the input.
    MonaghanBalsara {
        /// Linear coefficient α.
        alpha: f64,
        /// Quadratic coefficient β.
        beta: f64,
    },
}

impl Default for Viscosity {
    /// StarSmasher's default: Monaghan with Balsara switch, α = 1, β = 2.
    fn default() -> Self {
        Viscosity::MonaghanBalsara {
            alpha: 1.0,
            beta: 2.0,
        }
    }
}

impl Viscosity {
    /// The coefficients (α, β); (0, 0) when off.
    pub fn coefficients(&self) -> (f64, f64) {
        match *self {
            Viscosity::Off => (0.0, 0.0),
            Viscosity::Monaghan { alpha, beta } | Viscosity::MonaghanBalsara { alpha, beta } => {
                (alpha, beta)
            }
        }
    }

    /// Whether the Balsara factors of the input enter Π_ij.
    pub fn uses_balsara(&self) -> bool {
        matches!(self, Viscosity::MonaghanBalsara { .. })
    }

    /// Checks that α and β are finite and ≥ 0.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `alpha` or `beta`.
    pub fn validate(&self) -> Result<()> {
        let (alpha, beta) = self.coefficients();
        for (name, value) in [("alpha", alpha), ("beta", beta)] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(Error::InvalidParameter {
                    name: name.to_string(),
                    message: format!(
                        "{value} given; viscosity coefficients must be finite and ≥ 0"
                    ),
                });
            }
        }
        Ok(())
    }
}

/// Per-particle inputs of [`hydro_forces`], every slice in original particle order.
#[derive(Clone, Copy, Debug)]
pub struct HydroInput<'a> {
    /// Masses m.
    pub masses: &'a [f64],
    /// Smoothing lengths h (support 2h).
    pub smoothing_length: &'a [f64],
    /// Densities ρ.
    pub density: &'a [f64],
    /// Velocities v.
    pub velocity: &'a [Vec3],
    /// Pressures P.
    pub pressure: &'a [f64],
    /// Sound speeds c.
    pub sound_speed: &'a [f64],
    /// Balsara factors f ([`balsara_factors`]); read only with [`Viscosity::MonaghanBalsara`]
    /// (pass ones otherwise).
    pub balsara: &'a [f64],
    /// The grad-h terms: `Some` for the forces (G1)–(G2), `None` for (H2)–(H3).
    pub grad_h: Option<GradHTerms<'a>>,
    /// The energy equation.
    pub energy_equation: EnergyEquation,
}

impl<'a> HydroInput<'a> {
    /// The input of the gather-scatter forces with the own-pressure energy equation; see
    /// [`with_grad_h`](Self::with_grad_h) and
    /// [`with_energy_equation`](Self::with_energy_equation).
    pub fn new(
        masses: &'a [f64],
        smoothing_length: &'a [f64],
        density: &'a [f64],
        velocity: &'a [Vec3],
        pressure: &'a [f64],
        sound_speed: &'a [f64],
        balsara: &'a [f64],
    ) -> Self {
        HydroInput {
            masses,
            smoothing_length,
            density,
            velocity,
            pressure,
            sound_speed,
            balsara,
            grad_h: None,
            energy_equation: EnergyEquation::default(),
        }
    }

    /// With the grad-h terms `terms` (`None`: the gather-scatter forces).
    pub fn with_grad_h(mut self, terms: Option<GradHTerms<'a>>) -> Self {
        self.grad_h = terms;
        self
    }

    /// With the energy equation `energy_equation`.
    pub fn with_energy_equation(mut self, energy_equation: EnergyEquation) -> Self {
        self.energy_equation = energy_equation;
        self
    }
}

/// Per-particle outputs of [`hydro_forces`], every slice in original particle order.
#[derive(Debug)]
pub struct HydroOutput<'a> {
    /// Hydrodynamic acceleration dv/dt of (H2).
    pub acceleration: &'a mut [Vec3],
    /// du/dt of (H3).
    pub internal_energy_rate: &'a mut [f64],
    /// max_j v_sig,ij of (H7) over the pairs of each particle (i included): the Courant step is
    /// C h_i / this.
    pub max_signal_speed: &'a mut [f64],
}

/// Checks that every value of `values` satisfies `ok`, naming the first that does not.
fn check_values(
    values: &[f64],
    field: &'static str,
    reason: &'static str,
    ok: impl Fn(f64) -> bool,
) -> Result<()> {
    match values.iter().position(|&v| !ok(v)) {
        Some(index) => Err(Error::InvalidParticle {
            index,
            field,
            value: values[index],
            reason,
        }),
        None => Ok(()),
    }
}

fn check_h_rho(smoothing_length: &[f64], density: &[f64]) -> Result<()> {
    check_values(
        smoothing_length,
        "h",
        "smoothing length must be finite and > 0",
        |h| h.is_finite() && h > 0.0,
    )?;
    check_values(density, "rho", "density must be finite and > 0", |rho| {
        rho.is_finite() && rho > 0.0
    })
}

fn check_hydro(
    n: usize,
    input: &HydroInput,
    viscosity: &Viscosity,
    out: &HydroOutput,
) -> Result<()> {
    check_lengths(
        n,
        &[
            ("masses", input.masses.len()),
            ("smoothing_length", input.smoothing_length.len()),
            ("density", input.density.len()),
            ("velocity", input.velocity.len()),
            ("pressure", input.pressure.len()),
            ("sound_speed", input.sound_speed.len()),
            ("balsara", input.balsara.len()),
            ("acceleration", out.acceleration.len()),
            ("internal_energy_rate", out.internal_energy_rate.len()),
            ("max_signal_speed", out.max_signal_speed.len()),
        ],
    )?;
    viscosity.validate()?;
    check_h_rho(input.smoothing_length, input.density)?;
    check_values(
        input.pressure,
        "P",
        "pressure must be finite",
        f64::is_finite,
    )?;
    check_values(
        input.sound_speed,
        "c",
        "sound speed must be finite and ≥ 0",
        |c| c.is_finite() && c >= 0.0,
    )?;
    if viscosity.uses_balsara() {
        check_values(
            input.balsara,
            "balsara",
            "Balsara factor must be finite and ≥ 0",
            |f| f.is_finite() && f >= 0.0,
        )?;
    }
    if let Some(g) = &input.grad_h {
        check_lengths(n, &[("omega", g.omega.len())])?;
        if !g.gravity.is_empty() {
            check_lengths(n, &[("zeta", g.gravity.len())])?;
        }
        check_values(g.omega, "omega", "Ω must be finite and > 0", |w| {
            w.is_finite() && w > 0.0
        })?;
        check_values(g.gravity, "zeta", "ζ must be finite", f64::is_finite)?;
    }
    Ok(())
}

fn check_gradients(
    n: usize,
    masses: &[f64],
    smoothing_length: &[f64],
    density: &[f64],
    velocity: &[Vec3],
    divergence: &[f64],
    curl: &[f64],
) -> Result<()> {
    check_lengths(
        n,
        &[
            ("masses", masses.len()),
            ("smoothing_length", smoothing_length.len()),
            ("density", density.len()),
            ("velocity", velocity.len()),
            ("divergence", divergence.len()),
            ("curl", curl.len()),
        ],
    )?;
    check_h_rho(smoothing_length, density)
}

#[cfg(test)]
pub(crate) mod test_support {
    //! Random inputs shared by the tests of the hydro modules.
    use crate::math::Vec3;
    use crate::setup::Xoshiro256PlusPlus;

    pub(crate) fn uniform(rng: &mut Xoshiro256PlusPlus, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * rng.uniform_f64()
    }

    pub(crate) fn random_vec(rng: &mut Xoshiro256PlusPlus, scale: f64) -> Vec3 {
        std::array::from_fn(|_| uniform(rng, -scale, scale))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn viscosity_choices() {
        assert_eq!(
            Viscosity::default(),
            Viscosity::MonaghanBalsara {
                alpha: 1.0,
                beta: 2.0
            }
        );
        assert_eq!(Viscosity::Off.coefficients(), (0.0, 0.0));
        assert!(!Viscosity::Monaghan {
            alpha: 1.0,
            beta: 2.0
        }
        .uses_balsara());
        assert!(Viscosity::default().uses_balsara());
        assert!(Viscosity::default().validate().is_ok());
        let err = Viscosity::Monaghan {
            alpha: -1.0,
            beta: 2.0,
        }
        .validate()
        .unwrap_err();
        assert!(matches!(&err, Error::InvalidParameter { name, .. } if name == "alpha"));
        let err = Viscosity::MonaghanBalsara {
            alpha: 1.0,
            beta: f64::NAN,
        }
        .validate()
        .unwrap_err();
        assert!(matches!(&err, Error::InvalidParameter { name, .. } if name == "beta"));
    }
}
