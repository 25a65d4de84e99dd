//! Equations of state: pressure and sound speed from density and specific internal energy.
//!
//! | type | pressure | sound speed | source |
//! |---|---|---|---|
//! | [`IdealGas`] | P = (γ − 1) ρ u | c = √(γ P / ρ) | Monaghan (1992); Price (2012); Rasio & Shapiro (1992) |
//! | [`Isothermal`] | P = c_s² ρ | c = c_s | Monaghan (1992); Price (2012) |
//! | [`Polytropic`] | P = K ρ^γ | c = √(γ P / ρ) | Chandrasekhar (1939), ch. IV; Price (2012) |
//! | [`GasRadiation`] | P = ρ k T/(μ m_u) + a T⁴/3 | c = √(Γ₁ P / ρ) | Chandrasekhar (1939), ch. II; Cox & Giuli (1968), ch. 9 |
//!
//! The ideal gas is the equation of state of Rasio & Shapiro (1992) and StarSmasher (γ = 5/3 for
//! the stellar runs); the polytrope is the barotropic form used for building and relaxing stars.
//! The sound speed is the adiabatic one, c² = (∂P/∂ρ)_s, which the unit tests check by finite
//! differences along an adiabat (u ∝ ρ^{γ−1} for the ideal gas, from du = (P/ρ²) dρ).
//!
//! The ideal gas plus radiation is StarSmasher's `neos = 1`: a fully ionised monatomic gas in
//! local thermodynamic equilibrium with black-body radiation, u = 3kT/(2μ m_u) + aT⁴/ρ. It needs
//! the mean molecular weight μ of each particle (or one μ for the whole run), so it is evaluated
//! through [`EquationOfState::evaluate`] and [`pressure_and_sound_speed_with_mu`]; T comes from a
//! bracketed Newton solve of the quartic in T ([`GasRadiation::temperature_of`]).
//!
//! Symbols: ρ density, u specific internal energy, P pressure, c sound speed, γ adiabatic index,
//! K polytropic constant, c_s isothermal sound speed, T temperature (K), μ mean molecular weight
//! (in atomic mass units m_u), k Boltzmann's constant, a the radiation constant, β = P_gas/P,
//! Γ₁ = (∂ ln P/∂ ln ρ)_s.
//!
//! References: Monaghan (1992, ARA&A 30, 543); Price (2012, J. Comput. Phys. 231, 759);
//! Rasio & Shapiro (1992, ApJ 401, 226); Chandrasekhar (1939, *An Introduction to the Study of
//! Stellar Structure*); Cox & Giuli (1968, *Principles of Stellar Structure*).
//!
//! Dependencies: [`error`](crate::error).

use rayon::prelude::*;

use crate::error::{Error, Result};

/// Pressure and sound speed as functions of density and specific internal energy.
///
/// Implementations are pure functions of their arguments, so loops may call them in any order and
/// on any thread. They assume ρ > 0 and, where u enters, u ≥ 0 (a negative u gives a negative
/// pressure and a NaN sound speed); [`pressure_and_sound_speed`] checks both.
pub trait EquationOfState: Send + Sync {
    /// Pressure P(ρ, u).
    fn pressure(&self, density: f64, internal_energy: f64) -> f64;
    /// Adiabatic sound speed c(ρ, u) = √((∂P/∂ρ)_s).
    fn sound_speed(&self, density: f64, internal_energy: f64) -> f64;
    /// Short name (`ideal-gas`, `isothermal`, `polytropic`, `gas-radiation`).
    fn name(&self) -> &'static str;
    /// Whether [`evaluate`](Self::evaluate) reads the mean molecular weight μ of the particle
    /// (then [`pressure_and_sound_speed_with_mu`] requires every μ to be finite and > 0).
    fn uses_mean_molecular_weight(&self) -> bool {
        false
    }
    /// Pressure and sound speed of a particle of mean molecular weight `mean_molecular_weight`.
    /// The default ignores μ and returns ([`pressure`](Self::pressure),
    /// [`sound_speed`](Self::sound_speed)) bit for bit.
    fn evaluate(
        &self,
        density: f64,
        internal_energy: f64,
        mean_molecular_weight: f64,
    ) -> (f64, f64) {
        let _ = mean_molecular_weight;
        (
            self.pressure(density, internal_energy),
            self.sound_speed(density, internal_energy),
        )
    }
    /// Temperature in K of a particle of mean molecular weight μ, where the equation of state
    /// defines one (`None` otherwise, and for a μ that is not finite and > 0 when it is needed).
    fn temperature(
        &self,
        density: f64,
        internal_energy: f64,
        mean_molecular_weight: f64,
    ) -> Option<f64> {
        let _ = (density, internal_energy, mean_molecular_weight);
        None
    }
}

fn invalid(name: &str, message: String) -> Error {
    Error::InvalidParameter {
        name: name.to_string(),
        message,
    }
}

/// The ideal gas: P = (γ − 1) ρ u (Monaghan 1992; Price 2012; Rasio & Shapiro 1992).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IdealGas {
    gamma: f64,
}

impl IdealGas {
    /// An ideal gas of adiabatic index `gamma`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `gamma` unless γ is finite and > 1 (γ = 1 makes the
    /// pressure vanish for every u; the isothermal limit is [`Isothermal`]).
    pub fn new(gamma: f64) -> Result<Self> {
        if !(gamma.is_finite() && gamma > 1.0) {
            return Err(invalid(
                "gamma",
                format!("{gamma} given; an ideal gas needs a finite γ > 1"),
            ));
        }
        Ok(IdealGas { gamma })
    }

    /// The monatomic gas of the stellar runs, γ = 5/3.
    pub fn monatomic() -> Self {
        IdealGas { gamma: 5.0 / 3.0 }
    }

    /// The adiabatic index γ.
    pub fn gamma(&self) -> f64 {
        self.gamma
    }
}

impl EquationOfState for IdealGas {
    #[inline]
    fn pressure(&self, density: f64, internal_energy: f64) -> f64 {
        // Ideal gas (Monaghan 1992; Price 2012): P = (γ − 1) ρ u.
        (self.gamma - 1.0) * density * internal_energy
    }
    #[inline]
    fn sound_speed(&self, density: f64, internal_energy: f64) -> f64 {
        // Adiabatic sound speed (Price 2012): c² = (∂P/∂ρ)_s = γ P/ρ = γ (γ − 1) u.
        (self.gamma * self.pressure(density, internal_energy) / density).sqrt()
    }
    fn name(&self) -> &'static str {
        "ideal-gas"
    }
    /// T = (γ − 1) μ m_u u / k: the temperature of an ideal gas of mean molecular weight μ.
    fn temperature(
        &self,
        _density: f64,
        internal_energy: f64,
        mean_molecular_weight: f64,
    ) -> Option<f64> {
        let mu = mean_molecular_weight;
        (mu.is_finite() && mu > 0.0)
            .then(|| (self.gamma - 1.0) * mu * internal_energy / GAS_CONSTANT)
    }
}

/// The isothermal gas: P = c_s² ρ, c = c_s (Monaghan 1992; Price 2012). The internal
/// energy does not enter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Isothermal {
    sound_speed: f64,
}

impl Isothermal {
    /// An isothermal gas of sound speed `sound_speed`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `sound_speed` unless it is finite and > 0.
    pub fn new(sound_speed: f64) -> Result<Self> {
        if !(sound_speed.is_finite() && sound_speed > 0.0) {
            return Err(invalid(
                "sound_speed",
                format!("{sound_speed} given; it must be finite and > 0"),
            ));
        }
        Ok(Isothermal { sound_speed })
    }

    /// The isothermal sound speed c_s.
    pub fn isothermal_sound_speed(&self) -> f64 {
        self.sound_speed
    }
}

impl EquationOfState for Isothermal {
    #[inline]
    fn pressure(&self, density: f64, _internal_energy: f64) -> f64 {
        // Isothermal gas (Monaghan 1992): P = c_s² ρ.
        self.sound_speed * self.sound_speed * density
    }
    #[inline]
    fn sound_speed(&self, _density: f64, _internal_energy: f64) -> f64 {
        self.sound_speed
    }
    fn name(&self) -> &'static str {
        "isothermal"
    }
}

/// The polytrope: P = K ρ^γ, c = √(γ P/ρ) (Chandrasekhar 1939, ch. IV; Price 2012), γ = 1 + 1/n
/// for polytropic index n. The internal energy does not enter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Polytropic {
    k: f64,
    gamma: f64,
}

impl Polytropic {
    /// A polytrope P = K ρ^γ.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `k` unless K is finite and > 0, or `gamma` unless γ is
    /// finite and > 0.
    pub fn new(k: f64, gamma: f64) -> Result<Self> {
        if !(k.is_finite() && k > 0.0) {
            return Err(invalid(
                "k",
                format!("{k} given; the polytropic constant must be finite and > 0"),
            ));
        }
        if !(gamma.is_finite() && gamma > 0.0) {
            return Err(invalid(
                "gamma",
                format!("{gamma} given; a polytrope needs a finite γ > 0"),
            ));
        }
        Ok(Polytropic { k, gamma })
    }

    /// The polytropic constant K.
    pub fn k(&self) -> f64 {
        self.k
    }

    /// The exponent γ.
    pub fn gamma(&self) -> f64 {
        self.gamma
    }
}

impl EquationOfState for Polytropic {
    #[inline]
    fn pressure(&self, density: f64, _internal_energy: f64) -> f64 {
        // Polytrope (Chandrasekhar 1939, ch. IV): P = K ρ^γ.
        self.k * density.powf(self.gamma)
    }
    #[inline]
    fn sound_speed(&self, density: f64, internal_energy: f64) -> f64 {
        // Barotropic sound speed: c² = dP/dρ = γ K ρ^{γ−1} = γ P/ρ.
        (self.gamma * self.pressure(density, internal_energy) / density).sqrt()
    }
    fn name(&self) -> &'static str {
        "polytropic"
    }
}

/// Boltzmann's constant k in erg K⁻¹ (CODATA 2018, exact).
pub const BOLTZMANN_CGS: f64 = 1.380_649e-16;

/// The atomic mass unit m_u in g (CODATA 2018).
pub const ATOMIC_MASS_UNIT_G: f64 = 1.660_539_066_60e-24;

/// The radiation constant a = 4σ/c in erg cm⁻³ K⁻⁴ (CODATA 2018 σ = 5.670374419·10⁻⁵
/// erg cm⁻² s⁻¹ K⁻⁴ and c = 2.99792458·10¹⁰ cm s⁻¹; a ≈ 7.5657·10⁻¹⁵).
pub const RADIATION_CONSTANT_CGS: f64 = 4.0 * 5.670_374_419e-5 / 2.997_924_58e10;

/// The code unit of specific energy, G M☉/R☉, in erg g⁻¹, from StarSmasher's G, M☉ and R☉ as
/// `setup::star::units` has them (kept here so that this module needs nothing above `error`; a
/// unit test checks that the two agree).
const SPECIFIC_ENERGY_CGS: f64 = 6.674e-8 * 1.9891e33 / 6.9599e10;

/// The code unit of pressure and energy density, G M☉²/R☉⁴, in dyn cm⁻² (as
/// [`SPECIFIC_ENERGY_CGS`]).
const PRESSURE_CGS: f64 = SPECIFIC_ENERGY_CGS * 1.9891e33 / (6.9599e10 * 6.9599e10 * 6.9599e10);

/// k/m_u in code units of specific energy per K (G M☉/R☉ per K, with StarSmasher's M☉, R☉ and G
/// of `setup::star::units`): the gas of mean molecular weight μ has P = ρ T · `GAS_CONSTANT`/μ.
pub const GAS_CONSTANT: f64 = BOLTZMANN_CGS / ATOMIC_MASS_UNIT_G / SPECIFIC_ENERGY_CGS;

/// a in code units of energy density per K⁴ (G M☉²/R☉⁴ per K⁴).
pub const RADIATION_CONSTANT: f64 = RADIATION_CONSTANT_CGS / PRESSURE_CGS;

/// The adiabatic index of the gas in [`GasRadiation`] (fully ionised, monatomic).
const GAS_GAMMA: f64 = 5.0 / 3.0;

/// Most Newton or bisection steps of [`GasRadiation::temperature_of`]. From the bracket
/// [T_max/2, T_max] bisection alone reaches the double-precision resolution in 53 steps; Newton
/// needs fewer than 10.
const MAX_TEMPERATURE_STEPS: usize = 100;

/// The mean molecular weight of a fully ionised gas of hydrogen, helium and metal mass fractions
/// X, Y, Z: μ = 1/(2X + 3Y/4 + Z/2) (each metal atom gives about A/2 particles per A m_u; Clayton
/// 1968, eq. 2-15).
///
/// # Errors
/// [`Error::InvalidParameter`] naming `X`, `Y` or `Z` for a fraction that is not finite and in
/// [0, 1], or `Z` when X + Y + Z differs from 1 by more than 10⁻⁶.
pub fn fully_ionised_mu(x: f64, y: f64, z: f64) -> Result<f64> {
    for (name, v) in [("X", x), ("Y", y), ("Z", z)] {
        if !(v.is_finite() && (0.0..=1.0).contains(&v)) {
            return Err(invalid(
                name,
                format!("{v} given; a mass fraction must be in [0, 1]"),
            ));
        }
    }
    let sum = x + y + z;
    if (sum - 1.0).abs() > 1e-6 {
        return Err(invalid(
            "Z",
            format!("X + Y + Z = {sum}; the mass fractions must add up to 1 (within 1e-6)"),
        ));
    }
    Ok(1.0 / (2.0 * x + 0.75 * y + 0.5 * z))
}

/// Ideal gas plus radiation (StarSmasher `neos = 1`): P = ρ k T/(μ m_u) + a T⁴/3 and
/// u = 3 k T/(2 μ m_u) + a T⁴/ρ, in code units (G = 1, M☉, R☉) with T in K.
///
/// The sound speed is c = √(Γ₁ P/ρ) with the first adiabatic exponent of the mixture
/// (Chandrasekhar 1939, ch. II; Cox & Giuli 1968, §9.13), β = P_gas/P and γ = 5/3:
/// Γ₁ = β + (4 − 3β)² (γ − 1)/(β + 12 (γ − 1)(1 − β)), which runs from 5/3 (β = 1) to 4/3
/// (β = 0).
///
/// μ is either fixed for the run ([`GasRadiation::with_mu`]) or taken from each particle
/// ([`GasRadiation::per_particle`], through [`EquationOfState::evaluate`]). Without a fixed μ the
/// two-argument [`pressure`](EquationOfState::pressure) and
/// [`sound_speed`](EquationOfState::sound_speed) have no μ to use and return NaN.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GasRadiation {
    mu: Option<f64>,
}

impl GasRadiation {
    /// The gas whose μ comes from each particle.
    pub fn per_particle() -> Self {
        GasRadiation { mu: None }
    }

    /// The gas of one mean molecular weight `mu` for every particle (the particles' own μ are
    /// ignored).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `mu` unless μ is finite and > 0.
    pub fn with_mu(mu: f64) -> Result<Self> {
        if !(mu.is_finite() && mu > 0.0) {
            return Err(invalid(
                "mu",
                format!("{mu} given; the mean molecular weight must be finite and > 0"),
            ));
        }
        Ok(GasRadiation { mu: Some(mu) })
    }

    /// The fixed μ, if any.
    pub fn mean_molecular_weight(&self) -> Option<f64> {
        self.mu
    }

    /// The μ used for a particle whose own μ is `particle_mu`.
    #[inline]
    fn mu_for(&self, particle_mu: f64) -> f64 {
        self.mu.unwrap_or(particle_mu)
    }

    /// P and u at density ρ, temperature T (K) and mean molecular weight μ: the forward form of
    /// the equation of state.
    pub fn pressure_and_energy(density: f64, temperature: f64, mu: f64) -> (f64, f64) {
        let gas = GAS_CONSTANT * temperature / mu;
        let t4 = RADIATION_CONSTANT * temperature.powi(4);
        (
            density * gas + t4 / 3.0,
            gas / (GAS_GAMMA - 1.0) + t4 / density,
        )
    }

    /// The temperature T (K) at which u(ρ, T, μ) = `internal_energy`.
    ///
    /// With g = 3k/(2μ m_u) and r = a/ρ, T solves f(T) = r T⁴ + g T − u = 0, and f is increasing
    /// and convex for T ≥ 0. Each term alone bounds the root: T ≤ T_max = min(u/g, (u/r)^{1/4}),
    /// and f(T_max/2) ≤ (1/2 + 1/16 − 1) u < 0, so the root lies in [T_max/2, T_max]. In the
    /// variable x = T/T_max this is A x + B x⁴ = 1 with A = T_max g/u ≤ 1 and B = T_max⁴ r/u ≤ 1.
    /// Newton's method from x = 1 (where f ≥ 0) then decreases monotonically to the root; every
    /// step that would leave the current bracket is replaced by a bisection. The solve stops when
    /// a Newton step changes x by at most 4 ε x (ε the double-precision epsilon), i.e. at a
    /// relative accuracy of a few 10⁻¹⁶ (at most 6 steps over ρ from 10⁻¹² to 10³ and T from 10³
    /// to 10¹⁰ K), or after 100 steps.
    ///
    /// u = 0 gives T = 0; a u or ρ or μ that is not finite and > 0 gives NaN.
    pub fn temperature_of(density: f64, internal_energy: f64, mu: f64) -> f64 {
        let u = internal_energy;
        if u == 0.0 {
            return 0.0;
        }
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if !(positive(u) && positive(density) && positive(mu)) {
            return f64::NAN;
        }
        let g = GAS_CONSTANT / (mu * (GAS_GAMMA - 1.0));
        let r = RADIATION_CONSTANT / density;
        let t_gas = u / g;
        let t_rad = (u / r).sqrt().sqrt();
        let t_max = t_gas.min(t_rad);
        let a = (t_max / t_gas).min(1.0);
        let b = (t_max / t_rad).powi(4).min(1.0);
        let (mut lo, mut hi) = (0.5, 1.0);
        let mut x = 1.0_f64;
        for _ in 0..MAX_TEMPERATURE_STEPS {
            let x3 = x * x * x;
            let f = a * x + b * x3 * x - 1.0;
            if f > 0.0 {
                hi = x;
            } else if f < 0.0 {
                lo = x;
            } else {
                break;
            }
            let newton = x - f / (a + 4.0 * b * x3);
            if (newton - x).abs() <= 4.0 * f64::EPSILON * x {
                x = newton;
                break;
            }
            x = if newton > lo && newton < hi {
                newton
            } else {
                0.5 * (lo + hi)
            };
        }
        x * t_max
    }

    /// Γ₁ of the gas–radiation mixture at gas-pressure fraction β = P_gas/P (γ = 5/3).
    pub fn gamma1(beta: f64) -> f64 {
        let gm1 = GAS_GAMMA - 1.0;
        let q = 4.0 - 3.0 * beta;
        beta + q * q * gm1 / (beta + 12.0 * gm1 * (1.0 - beta))
    }

    /// (P, c, T) at ρ, u and μ.
    fn state(density: f64, internal_energy: f64, mu: f64) -> (f64, f64, f64) {
        let t = Self::temperature_of(density, internal_energy, mu);
        let p_gas = density * GAS_CONSTANT * t / mu;
        let p = p_gas + RADIATION_CONSTANT * t.powi(4) / 3.0;
        if p == 0.0 {
            return (0.0, 0.0, t);
        }
        let c = (Self::gamma1(p_gas / p) * p / density).sqrt();
        (p, c, t)
    }
}

impl EquationOfState for GasRadiation {
    fn pressure(&self, density: f64, internal_energy: f64) -> f64 {
        Self::state(density, internal_energy, self.mu.unwrap_or(f64::NAN)).0
    }
    fn sound_speed(&self, density: f64, internal_energy: f64) -> f64 {
        Self::state(density, internal_energy, self.mu.unwrap_or(f64::NAN)).1
    }
    fn name(&self) -> &'static str {
        "gas-radiation"
    }
    fn uses_mean_molecular_weight(&self) -> bool {
        self.mu.is_none()
    }
    fn evaluate(
        &self,
        density: f64,
        internal_energy: f64,
        mean_molecular_weight: f64,
    ) -> (f64, f64) {
        let (p, c, _) = Self::state(density, internal_energy, self.mu_for(mean_molecular_weight));
        (p, c)
    }
    fn temperature(
        &self,
        density: f64,
        internal_energy: f64,
        mean_molecular_weight: f64,
    ) -> Option<f64> {
        let mu = self.mu_for(mean_molecular_weight);
        (mu.is_finite() && mu > 0.0).then(|| Self::temperature_of(density, internal_energy, mu))
    }
}

/// [`pressure_and_sound_speed`] for particles of mean molecular weights `mean_molecular_weight`,
/// through [`EquationOfState::evaluate`]. For an equation of state that does not use μ the
/// results are those of [`pressure_and_sound_speed`], bit for bit, and μ is not checked.
///
/// # Errors
/// Those of [`pressure_and_sound_speed`] (with `mean_molecular_weight` among the lengths
/// checked), and [`Error::InvalidParticle`] naming `mu` for the first particle whose μ is not
/// finite and > 0 when the equation of state uses μ.
pub fn pressure_and_sound_speed_with_mu<E: EquationOfState + ?Sized>(
    eos: &E,
    density: &[f64],
    internal_energy: &[f64],
    mean_molecular_weight: &[f64],
    pressure: &mut [f64],
    sound_speed: &mut [f64],
) -> Result<()> {
    crate::error::check_lengths(
        density.len(),
        &[("mean_molecular_weight", mean_molecular_weight.len())],
    )?;
    if !eos.uses_mean_molecular_weight() {
        return pressure_and_sound_speed(eos, density, internal_energy, pressure, sound_speed);
    }
    check_inputs(density, internal_energy, pressure, sound_speed)?;
    if let Some(i) = mean_molecular_weight
        .iter()
        .position(|&mu| !(mu.is_finite() && mu > 0.0))
    {
        return Err(Error::InvalidParticle {
            index: i,
            field: "mu",
            value: mean_molecular_weight[i],
            reason: "the gas + radiation equation of state needs a mean molecular weight that \
                     is finite and > 0 (set [eos] mu, or X, Y and Z)",
        });
    }
    pressure
        .par_iter_mut()
        .zip(sound_speed.par_iter_mut())
        .zip(
            density
                .par_iter()
                .zip(internal_energy.par_iter())
                .zip(mean_molecular_weight.par_iter()),
        )
        .for_each(|((p, c), ((&rho, &u), &mu))| {
            (*p, *c) = eos.evaluate(rho, u, mu);
        });
    Ok(())
}

/// Fills `pressure` and `sound_speed` from `density` and `internal_energy` with `eos`, particle by
/// particle (in parallel; each entry depends only on its own inputs, so the result does not depend
/// on the number of threads).
///
/// # Errors
/// [`Error::LengthMismatch`] if the slices differ in length; [`Error::InvalidParticle`] naming
/// `rho` for a density that is not finite and > 0, or `u` for an internal energy that is not
/// finite and ≥ 0 (the first such particle in index order).
pub fn pressure_and_sound_speed<E: EquationOfState + ?Sized>(
    eos: &E,
    density: &[f64],
    internal_energy: &[f64],
    pressure: &mut [f64],
    sound_speed: &mut [f64],
) -> Result<()> {
    check_inputs(density, internal_energy, pressure, sound_speed)?;
    pressure
        .par_iter_mut()
        .zip(sound_speed.par_iter_mut())
        .zip(density.par_iter().zip(internal_energy.par_iter()))
        .for_each(|((p, c), (&rho, &u))| {
            *p = eos.pressure(rho, u);
            *c = eos.sound_speed(rho, u);
        });
    Ok(())
}

/// The checks of [`pressure_and_sound_speed`].
fn check_inputs(
    density: &[f64],
    internal_energy: &[f64],
    pressure: &[f64],
    sound_speed: &[f64],
) -> Result<()> {
    let n = density.len();
    crate::error::check_lengths(
        n,
        &[
            ("internal_energy", internal_energy.len()),
            ("pressure", pressure.len()),
            ("sound_speed", sound_speed.len()),
        ],
    )?;
    if let Some(i) = density
        .iter()
        .position(|&rho| !(rho.is_finite() && rho > 0.0))
    {
        return Err(Error::InvalidParticle {
            index: i,
            field: "rho",
            value: density[i],
            reason: "density must be finite and > 0",
        });
    }
    if let Some(i) = internal_energy
        .iter()
        .position(|&u| !(u.is_finite() && u >= 0.0))
    {
        return Err(Error::InvalidParticle {
            index: i,
            field: "u",
            value: internal_energy[i],
            reason: "internal energy must be finite and ≥ 0",
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Central difference of `f` at `x` with relative step `eps`.
    fn central(f: impl Fn(f64) -> f64, x: f64, eps: f64) -> f64 {
        (f(x * (1.0 + eps)) - f(x * (1.0 - eps))) / (2.0 * eps * x)
    }

    #[test]
    fn ideal_gas_sound_speed_is_adiabatic_derivative() {
        // Along an adiabat du = (P/ρ²) dρ gives u = u₀ (ρ/ρ₀)^{γ−1}. Central differences with a
        // relative step 1e-5 have truncation ~1e-10 and rounding ~1e-11 relative; 1e-8 is a margin.
        for gamma in [1.1, 4.0 / 3.0, 5.0 / 3.0, 2.5] {
            let eos = IdealGas::new(gamma).unwrap();
            for (rho0, u0) in [(1.0, 1.0), (1e-3, 7.0), (250.0, 0.02)] {
                let p_along = |rho: f64| eos.pressure(rho, u0 * (rho / rho0).powf(gamma - 1.0));
                let c2_fd = central(p_along, rho0, 1e-5);
                let c = eos.sound_speed(rho0, u0);
                assert!(
                    (c * c - c2_fd).abs() <= 1e-8 * c2_fd,
                    "γ = {gamma}, ρ = {rho0}: {} vs {c2_fd}",
                    c * c
                );
                assert!((c * c - gamma * (gamma - 1.0) * u0).abs() <= 1e-14 * c * c);
            }
        }
    }

    #[test]
    fn polytrope_sound_speed_is_pressure_derivative() {
        for (k, gamma) in [(1.0, 5.0 / 3.0), (0.4, 2.0), (3.0, 1.2)] {
            let eos = Polytropic::new(k, gamma).unwrap();
            for rho in [1e-4, 0.3, 1.0, 80.0] {
                let c2_fd = central(|r| eos.pressure(r, 0.0), rho, 1e-5);
                let c = eos.sound_speed(rho, 123.0);
                assert!(
                    (c * c - c2_fd).abs() <= 1e-8 * c2_fd,
                    "K = {k}, γ = {gamma}, ρ = {rho}"
                );
            }
        }
    }

    #[test]
    fn formulas() {
        let gas = IdealGas::new(1.4).unwrap();
        assert!((gas.pressure(2.0, 3.0) - 0.4 * 6.0).abs() < 1e-15);
        assert_eq!(IdealGas::monatomic().gamma(), 5.0 / 3.0);
        let iso = Isothermal::new(0.5).unwrap();
        assert_eq!(iso.pressure(8.0, 100.0), 2.0);
        assert_eq!(iso.sound_speed(8.0, 100.0), 0.5);
        assert_eq!(iso.isothermal_sound_speed(), 0.5);
        // Isothermal: c² = P/ρ = dP/dρ.
        let c2_fd = central(|r| iso.pressure(r, 0.0), 3.0, 1e-5);
        assert!((c2_fd - 0.25).abs() < 1e-9);
        let poly = Polytropic::new(2.0, 2.0).unwrap();
        assert_eq!(poly.pressure(3.0, 0.0), 18.0);
        assert_eq!((poly.k(), poly.gamma()), (2.0, 2.0));
        assert_eq!(
            [gas.name(), iso.name(), poly.name()],
            ["ideal-gas", "isothermal", "polytropic"]
        );
    }

    #[test]
    fn constructors_reject_bad_parameters() {
        for gamma in [1.0, 0.5, -2.0, f64::NAN, f64::INFINITY] {
            let err = IdealGas::new(gamma).unwrap_err();
            assert!(
                matches!(&err, Error::InvalidParameter { name, .. } if name == "gamma"),
                "γ = {gamma}: {err}"
            );
        }
        for c in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(
                matches!(Isothermal::new(c), Err(Error::InvalidParameter { name, .. }) if name == "sound_speed")
            );
        }
        for k in [0.0, -1.0, f64::NAN] {
            assert!(
                matches!(Polytropic::new(k, 2.0), Err(Error::InvalidParameter { name, .. }) if name == "k")
            );
        }
        for gamma in [0.0, -1.0, f64::NAN, f64::NEG_INFINITY] {
            assert!(
                matches!(Polytropic::new(1.0, gamma), Err(Error::InvalidParameter { name, .. }) if name == "gamma")
            );
        }
    }

    #[test]
    fn batch_fill_checks_its_inputs() {
        let eos = IdealGas::monatomic();
        let rho = [1.0, 2.0, 0.5];
        let u = [1.0, 0.0, 3.0];
        let (mut p, mut c) = ([0.0; 3], [0.0; 3]);
        pressure_and_sound_speed(&eos, &rho, &u, &mut p, &mut c).unwrap();
        for i in 0..3 {
            assert_eq!(p[i], eos.pressure(rho[i], u[i]));
            assert_eq!(c[i], eos.sound_speed(rho[i], u[i]));
        }
        let dynamic: &dyn EquationOfState = &eos;
        pressure_and_sound_speed(dynamic, &rho, &u, &mut p, &mut c).unwrap();
        let err =
            pressure_and_sound_speed(&eos, &rho, &[1.0, -1.0, 1.0], &mut p, &mut c).unwrap_err();
        assert!(matches!(
            err,
            Error::InvalidParticle {
                index: 1,
                field: "u",
                ..
            }
        ));
        let err = pressure_and_sound_speed(&eos, &[1.0, 1.0, 0.0], &u, &mut p, &mut c).unwrap_err();
        assert!(matches!(
            err,
            Error::InvalidParticle {
                index: 2,
                field: "rho",
                ..
            }
        ));
        let err = pressure_and_sound_speed(&eos, &rho, &u, &mut p[..2], &mut c).unwrap_err();
        assert!(matches!(
            err,
            Error::LengthMismatch {
                what: "pressure",
                found: 2,
                expected: 3
            }
        ));
    }
}

#[cfg(test)]
mod gas_radiation_tests {
    use super::*;

    /// A solar-like composition, μ ≈ 0.617 (X = 0.7, Y = 0.28, Z = 0.02).
    const MU: f64 = 1.0 / 1.62;

    fn relative(a: f64, b: f64) -> f64 {
        (a - b).abs() / b.abs()
    }

    #[test]
    fn constants_in_code_units() {
        // The code units are those of `setup::star::units`, to the last bit or to rounding.
        use crate::setup::star::units;
        assert!(relative(SPECIFIC_ENERGY_CGS, units::SPECIFIC_ENERGY_CGS) < 1e-15);
        assert!(relative(PRESSURE_CGS, units::PRESSURE_CGS) < 1e-15);
        // k/m_u = 8.314·10⁷ erg g⁻¹ K⁻¹ over G M☉/R☉ = 1.907·10¹⁵ erg g⁻¹; a = 7.566·10⁻¹⁵ over
        // G M☉²/R☉⁴ = 1.125·10¹⁶ dyn cm⁻² (rounded inputs: 1e-3 relative).
        assert!(
            relative(GAS_CONSTANT, 8.314e7 / 1.9073e15) < 1e-3,
            "{GAS_CONSTANT}"
        );
        assert!(relative(RADIATION_CONSTANT_CGS, 7.5657e-15) < 1e-4);
        assert!(
            relative(RADIATION_CONSTANT, 7.5657e-15 / 1.1252e16) < 1e-3,
            "{RADIATION_CONSTANT}"
        );
    }

    #[test]
    fn round_trip_temperature_over_a_wide_grid() {
        // ρ from 10⁻¹² to 10³ code units (6·10⁻¹² to 6·10³ g cm⁻³) and T from 10³ to 10¹⁰ K: β
        // runs from 1 − 10⁻²⁰ to below 10⁻¹⁵. The solve stops at a step of 4ε, and u is a sum
        // of two positive terms, so T comes back to a few ε; 1e-12 leaves a wide margin.
        let mut worst: f64 = 0.0;
        let mut radiation_dominated = 0;
        for i in 0..=30 {
            let rho = 10f64.powf(-12.0 + 0.5 * i as f64);
            for j in 0..=28 {
                let t = 10f64.powf(3.0 + 0.25 * j as f64);
                for mu in [0.5, MU, 1.3, 4.0] {
                    let (p, u) = GasRadiation::pressure_and_energy(rho, t, mu);
                    let back = GasRadiation::temperature_of(rho, u, mu);
                    worst = worst.max(relative(back, t));
                    let (p2, _) = GasRadiation::with_mu(mu).unwrap().evaluate(rho, u, 0.0);
                    assert!(relative(p2, p) < 1e-11, "ρ = {rho}, T = {t}: P {p2} vs {p}");
                    if RADIATION_CONSTANT * t.powi(4) / 3.0 > 0.99 * p {
                        radiation_dominated += 1;
                    }
                }
            }
        }
        assert!(worst < 1e-12, "worst relative T error {worst:e}");
        assert!(radiation_dominated > 100, "{radiation_dominated}");
        assert_eq!(GasRadiation::temperature_of(1.0, 0.0, MU), 0.0);
        for (rho, u, mu) in [
            (0.0, 1.0, MU),
            (1.0, -1.0, MU),
            (1.0, 1.0, 0.0),
            (1.0, f64::NAN, MU),
        ] {
            assert!(GasRadiation::temperature_of(rho, u, mu).is_nan());
        }
    }

    #[test]
    fn pure_gas_and_pure_radiation_limits() {
        let eos = GasRadiation::per_particle();
        // Gas: ρ = 1 (5.9 g cm⁻³), T = 10⁴ K gives P_rad/P_gas ≈ 3·10⁻¹²; P departs from
        // (2/3) ρ u by −P_rad and c² from (5/3) P/ρ by O(P_rad/P), so 1e-10 bounds both.
        let (rho, t) = (1.0, 1e4);
        let (_, u) = GasRadiation::pressure_and_energy(rho, t, MU);
        let (p, c) = eos.evaluate(rho, u, MU);
        assert!(relative(p, 2.0 / 3.0 * rho * u) < 1e-10, "{p}");
        assert!(relative(p, rho * GAS_CONSTANT * t / MU) < 1e-10);
        assert!(relative(c * c, 5.0 / 3.0 * p / rho) < 1e-10);
        assert!(relative(GasRadiation::temperature_of(rho, u, MU), t) < 1e-12);
        // Radiation: ρ = 10⁻¹⁰, T = 10⁹ K gives P_gas/P_rad ≈ 3·10⁻¹¹: P = ρu/3 = aT⁴/3 and
        // c² = (4/3) P/ρ to O(P_gas/P) < 1e-9.
        let (rho, t) = (1e-10, 1e9);
        let (_, u) = GasRadiation::pressure_and_energy(rho, t, MU);
        let (p, c) = eos.evaluate(rho, u, MU);
        assert!(relative(p, rho * u / 3.0) < 1e-9, "{p}");
        assert!(relative(p, RADIATION_CONSTANT * t.powi(4) / 3.0) < 1e-9);
        assert!(relative(c * c, 4.0 / 3.0 * p / rho) < 1e-9);
        // Γ₁ runs from 5/3 to 4/3 and equals StarSmasher's form (32 − 24β − 3β²)/(24 − 21β).
        assert!(relative(GasRadiation::gamma1(1.0), 5.0 / 3.0) < 1e-15);
        assert!(relative(GasRadiation::gamma1(0.0), 4.0 / 3.0) < 1e-15);
        for k in 0..=20 {
            let b = k as f64 / 20.0;
            let other = (32.0 - 24.0 * b - 3.0 * b * b) / (24.0 - 21.0 * b);
            assert!(relative(GasRadiation::gamma1(b), other) < 1e-14, "β = {b}");
        }
    }

    /// u(ρ₁) along the adiabat through (ρ₀, u₀): du/dρ = P(ρ, u)/ρ² (the first law at fixed
    /// entropy) integrated with `steps` classical Runge–Kutta steps.
    fn adiabat(eos: &GasRadiation, rho0: f64, u0: f64, rho1: f64, steps: usize) -> f64 {
        let f = |rho: f64, u: f64| eos.evaluate(rho, u, MU).0 / (rho * rho);
        let d = (rho1 - rho0) / steps as f64;
        let (mut rho, mut u) = (rho0, u0);
        for _ in 0..steps {
            let k1 = f(rho, u);
            let k2 = f(rho + 0.5 * d, u + 0.5 * d * k1);
            let k3 = f(rho + 0.5 * d, u + 0.5 * d * k2);
            let k4 = f(rho + d, u + d * k3);
            u += d / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
            rho += d;
        }
        u
    }

    #[test]
    fn sound_speed_is_the_adiabatic_derivative() {
        // c² = Γ₁ P/ρ against (∂P/∂ρ)_s by central differences along the adiabat that the first
        // law defines. Steps ±10⁻⁴ ρ: truncation O(10⁻⁸) relative, RK4 error ≪ that with 8 steps,
        // rounding ~ε/10⁻⁴ ≈ 10⁻¹²; 1e-6 is the tolerance. States from β ≈ 1 to β ≈ 10⁻³.
        let eos = GasRadiation::per_particle();
        let eps = 1e-4;
        let mut betas = Vec::new();
        for (rho, t) in [
            (1.0, 1e6),
            (1.0, 7e7),
            (1e-3, 1e7),
            (1e-6, 1e7),
            (10.0, 1e9),
            (1e-8, 1e8),
        ] {
            let (p, u) = GasRadiation::pressure_and_energy(rho, t, MU);
            let plus = rho * (1.0 + eps);
            let minus = rho * (1.0 - eps);
            let p_plus = eos.evaluate(plus, adiabat(&eos, rho, u, plus, 8), MU).0;
            let p_minus = eos.evaluate(minus, adiabat(&eos, rho, u, minus, 8), MU).0;
            let c2_fd = (p_plus - p_minus) / (plus - minus);
            let c = eos.evaluate(rho, u, MU).1;
            assert!(
                relative(c * c, c2_fd) < 1e-6,
                "ρ = {rho}, T = {t}: c² = {} vs {c2_fd}",
                c * c
            );
            betas.push(rho * GAS_CONSTANT * t / MU / p);
        }
        assert!(betas.iter().any(|&b| b > 0.999) && betas.iter().any(|&b| b < 0.01));
    }

    #[test]
    fn entropy_is_constant_along_a_compression() {
        // s = (k/μ m_u) ln(T^{3/2}/ρ) + 4aT³/(3ρ) + const for the mixture: a compression by 8
        // integrated from the first law (2000 RK4 steps: error ~ (1/2000)⁴ relative) keeps s to
        // 1e-9 of its radiation part and of k/(μ m_u), states with β ≈ 0.5 and β ≈ 0.05.
        let eos = GasRadiation::per_particle();
        let entropy = |rho: f64, t: f64| {
            GAS_CONSTANT / MU * (1.5 * t.ln() - rho.ln())
                + 4.0 * RADIATION_CONSTANT * t.powi(3) / (3.0 * rho)
        };
        for (rho0, t0) in [(1.0, 6e7), (1e-3, 2e7)] {
            let (_, u0) = GasRadiation::pressure_and_energy(rho0, t0, MU);
            let rho1 = 8.0 * rho0;
            let u1 = adiabat(&eos, rho0, u0, rho1, 2000);
            let t1 = GasRadiation::temperature_of(rho1, u1, MU);
            let scale = GAS_CONSTANT / MU + 4.0 * RADIATION_CONSTANT * t0.powi(3) / (3.0 * rho0);
            let ds = (entropy(rho1, t1) - entropy(rho0, t0)).abs() / scale;
            assert!(ds < 1e-9, "ρ₀ = {rho0}: Δs / s-scale = {ds:e}");
            assert!(t1 > t0 * 1.5);
        }
    }

    #[test]
    fn mean_molecular_weight_sources_and_errors() {
        assert!(relative(fully_ionised_mu(0.7, 0.28, 0.02).unwrap(), MU) < 1e-15);
        assert!(relative(fully_ionised_mu(1.0, 0.0, 0.0).unwrap(), 0.5) < 1e-15);
        assert!(relative(fully_ionised_mu(0.0, 1.0, 0.0).unwrap(), 4.0 / 3.0) < 1e-15);
        for (x, y, z, key) in [
            (-0.1, 0.9, 0.2, "X"),
            (0.5, f64::NAN, 0.5, "Y"),
            (0.7, 0.2, 0.02, "Z"),
            (0.0, 0.0, 1.5, "Z"),
        ] {
            let e = fully_ionised_mu(x, y, z).unwrap_err();
            assert!(
                matches!(&e, Error::InvalidParameter { name, .. } if name == key),
                "{e}"
            );
        }
        for mu in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(
                matches!(GasRadiation::with_mu(mu), Err(Error::InvalidParameter { name, .. }) if name == "mu")
            );
        }
        let per = GasRadiation::per_particle();
        let fixed = GasRadiation::with_mu(MU).unwrap();
        assert!(per.uses_mean_molecular_weight() && !fixed.uses_mean_molecular_weight());
        assert_eq!(fixed.mean_molecular_weight(), Some(MU));
        assert!(per.pressure(1.0, 1.0).is_nan());
        assert_eq!(fixed.pressure(1.0, 1.0), per.evaluate(1.0, 1.0, MU).0);
        assert_eq!(fixed.evaluate(1.0, 1.0, -3.0), per.evaluate(1.0, 1.0, MU));
        assert_eq!(per.name(), "gas-radiation");

        let rho = [1.0, 2.0, 0.5, 1.0];
        let u = [1.0, 0.0, 3.0, 2.0];
        let mut mu = [MU, 0.6, 1.3, 0.62];
        let (mut p, mut c) = ([0.0; 4], [0.0; 4]);
        pressure_and_sound_speed_with_mu(&per, &rho, &u, &mu, &mut p, &mut c).unwrap();
        for i in 0..4 {
            assert_eq!((p[i], c[i]), per.evaluate(rho[i], u[i], mu[i]));
        }
        assert_eq!((p[1], c[1]), (0.0, 0.0));
        for bad in [0.0, -0.5, f64::NAN] {
            mu[2] = bad;
            let e =
                pressure_and_sound_speed_with_mu(&per, &rho, &u, &mu, &mut p, &mut c).unwrap_err();
            assert!(
                matches!(
                    e,
                    Error::InvalidParticle {
                        index: 2,
                        field: "mu",
                        ..
                    }
                ),
                "{e}"
            );
            assert!(e.to_string().contains('2'), "{e}");
            // A fixed μ, and the ideal gas, do not read the particles' μ.
            pressure_and_sound_speed_with_mu(&fixed, &rho, &u, &mu, &mut p, &mut c).unwrap();
            let ideal = IdealGas::monatomic();
            pressure_and_sound_speed_with_mu(&ideal, &rho, &u, &mu, &mut p, &mut c).unwrap();
            assert_eq!(p[2], ideal.pressure(rho[2], u[2]));
        }
        let e =
            pressure_and_sound_speed_with_mu(&per, &rho, &u, &mu[..3], &mut p, &mut c).unwrap_err();
        assert!(matches!(
            e,
            Error::LengthMismatch {
                what: "mean_molecular_weight",
                ..
            }
        ));
    }

    #[test]
    fn temperatures_of_the_equations_of_state() {
        // Ideal gas: T = (γ − 1) μ m_u u / k exactly inverts u = kT/((γ − 1) μ m_u).
        let gas = IdealGas::monatomic();
        let t = gas.temperature(1.0, 2.0, MU).unwrap();
        assert!(relative(t * GAS_CONSTANT / (MU * (5.0 / 3.0 - 1.0)), 2.0) < 1e-15);
        assert_eq!(gas.temperature(1.0, 2.0, 0.0), None);
        assert_eq!(
            Isothermal::new(1.0).unwrap().temperature(1.0, 2.0, MU),
            None
        );
        let per = GasRadiation::per_particle();
        let (_, u) = GasRadiation::pressure_and_energy(1.0, 3e7, MU);
        assert!(relative(per.temperature(1.0, u, MU).unwrap(), 3e7) < 1e-12);
        assert_eq!(per.temperature(1.0, u, 0.0), None);
    }
}
