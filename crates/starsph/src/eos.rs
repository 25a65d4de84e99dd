//! Equations of state: pressure and sound speed from density and specific internal energy.
//!
//! | type | pressure | sound speed | source |
//! |---|---|---|---|
//! | [`IdealGas`] | P = (γ − 1) ρ u | c = √(γ P / ρ) | Monaghan (1992); Price (2012); Rasio & Shapiro (1992) |
//! | [`Isothermal`] | P = c_s² ρ | c = c_s | Monaghan (1992); Price (2012) |
//! | [`Polytropic`] | P = K ρ^γ | c = √(γ P / ρ) | Chandrasekhar (1939), ch. IV; Price (2012) |
//!
//! The ideal gas is the equation of state of Rasio & Shapiro (1992) and StarSmasher (γ = 5/3 for
//! the stellar runs); the polytrope is the barotropic form used for building and relaxing stars.
//! The sound speed is the adiabatic one, c² = (∂P/∂ρ)_s, which the unit tests check by finite
//! differences along an adiabat (u ∝ ρ^{γ−1} for the ideal gas, from du = (P/ρ²) dρ).
//!
//! Symbols: ρ density, u specific internal energy, P pressure, c sound speed, γ adiabatic index,
//! K polytropic constant, c_s isothermal sound speed.
//!
//! References: Monaghan (1992, ARA&A 30, 543); Price (2012, J. Comput. Phys. 231, 759);
//! Rasio & Shapiro (1992, ApJ 401, 226); Chandrasekhar (1939, *An Introduction to the Study of
//! Stellar Structure*).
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
    /// Short name (`ideal-gas`, `isothermal`, `polytropic`).
    fn name(&self) -> &'static str;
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
