//! Code units of stellar runs and the cgs constants that convert to them, in one place
//! (`docs/FORMATS.md`: G = 1, mass unit M☉, length unit R☉, as StarSmasher).
//!
//! | quantity | code unit | in cgs |
//! |---|---|---|
//! | mass | M☉ | [`SOLAR_MASS_G`] g |
//! | length | R☉ | [`SOLAR_RADIUS_CM`] cm |
//! | density | M☉/R☉³ | [`DENSITY_CGS`] g cm⁻³ |
//! | pressure, energy density | G M☉²/R☉⁴ | [`PRESSURE_CGS`] dyn cm⁻² |
//! | specific energy | G M☉/R☉ | [`SPECIFIC_ENERGY_CGS`] erg g⁻¹ |
//! | time | √(R☉³/(G M☉)) | [`TIME_S`] s |

/// Newton's constant in cgs (cm³ g⁻¹ s⁻²), the value StarSmasher uses.
pub const G_CGS: f64 = 6.674e-8;

/// The solar mass in g (StarSmasher's `munit`).
pub const SOLAR_MASS_G: f64 = 1.9891e33;

/// The solar radius in cm (StarSmasher's `runit`).
pub const SOLAR_RADIUS_CM: f64 = 6.9599e10;

/// The code unit of density, M☉/R☉³, in g cm⁻³ (≈ 5.9).
pub const DENSITY_CGS: f64 = SOLAR_MASS_G / (SOLAR_RADIUS_CM * SOLAR_RADIUS_CM * SOLAR_RADIUS_CM);

/// The code unit of pressure, G M☉²/R☉⁴, in dyn cm⁻² (≈ 1.1·10¹⁶).
pub const PRESSURE_CGS: f64 = G_CGS * SOLAR_MASS_G * SOLAR_MASS_G
    / (SOLAR_RADIUS_CM * SOLAR_RADIUS_CM * SOLAR_RADIUS_CM * SOLAR_RADIUS_CM);

/// The code unit of specific energy, G M☉/R☉, in erg g⁻¹ (≈ 1.9·10¹⁵).
pub const SPECIFIC_ENERGY_CGS: f64 = G_CGS * SOLAR_MASS_G / SOLAR_RADIUS_CM;

/// The code unit of time, √(R☉³/(G M☉)), in s (≈ 1594).
pub const TIME_S: f64 = 1_593.613_83;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn units_are_consistent() {
        let t = (SOLAR_RADIUS_CM.powi(3) / (G_CGS * SOLAR_MASS_G)).sqrt();
        assert!((t / TIME_S - 1.0).abs() < 1e-6, "{t}");
        assert!((PRESSURE_CGS / (DENSITY_CGS * SPECIFIC_ENERGY_CGS) - 1.0).abs() < 1e-14);
    }
}
