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
//! - [`force_pair`] and [`velocity_gradient_pair`]: the pure pair terms (as SWIFT's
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
    balsara_factors, balsara_switch, force_pair, velocity_gradient_pair, ForcePair, ForceSide,
};
pub use reference::{hydro_forces_brute_force, velocity_gradients_brute_force};

use crate::error::{check_lengths, Error, Result};
use crate::math::Vec3;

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
