//! The particle store: struct-of-arrays, one `Vec` per quantity, all of length [`Particles::len`].
//!
//! Later physics (hydro, gravity, cooling) reads and writes these slices directly; functions take
//! the slices they need (`&[Vec3]`, `&[f64]`, `&mut [f64]`) rather than the whole store, so that the
//! data dependencies of each stage show in its signature.
//!
//! The fields cover everything a StarSmasher `out*.sph` particle record holds (see
//! `docs/FORMATS.md`), so that a snapshot read and written again loses nothing.

use crate::error::{Error, Result};
use crate::math::Vec3;

/// Struct-of-arrays particle data. Units are code units (G = 1, M☉, R☉ for stellar runs).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Particles {
    /// Positions `x, y, z`.
    pub position: Vec<Vec3>,
    /// Velocities `vx, vy, vz`.
    pub velocity: Vec<Vec3>,
    /// Accelerations `vxdot, vydot, vzdot`.
    pub acceleration: Vec<Vec3>,
    /// Masses `am`.
    pub mass: Vec<f64>,
    /// Smoothing lengths `hp` (kernel support is 2h).
    pub smoothing_length: Vec<f64>,
    /// Densities `rho`.
    pub density: Vec<f64>,
    /// Specific internal energy `u` (u = 0 marks a point mass in StarSmasher).
    pub internal_energy: Vec<f64>,
    /// du/dt (`udot`).
    pub internal_energy_rate: Vec<f64>,
    /// Gravitational potential per unit mass (`grpot`).
    pub potential: Vec<f64>,
    /// Mean molecular weight (`meanmolecular`).
    pub mean_molecular_weight: Vec<f64>,
    /// Which star the particle came from (`cc`).
    pub star: Vec<i32>,
    /// Velocity divergence ∇·v (`divv`).
    pub velocity_divergence: Vec<f64>,
    /// Gather neighbour count N_i: particles (self included) with r_ij < 2 h_i.
    pub neighbour_count: Vec<u32>,
}

impl Particles {
    /// An empty store.
    pub fn new() -> Self {
        Self::default()
    }

    /// A store of `n` particles with every field zeroed (mean molecular weight 0, star 0).
    pub fn zeroed(n: usize) -> Self {
        Particles {
            position: vec![[0.0; 3]; n],
            velocity: vec![[0.0; 3]; n],
            acceleration: vec![[0.0; 3]; n],
            mass: vec![0.0; n],
            smoothing_length: vec![0.0; n],
            density: vec![0.0; n],
            internal_energy: vec![0.0; n],
            internal_energy_rate: vec![0.0; n],
            potential: vec![0.0; n],
            mean_molecular_weight: vec![0.0; n],
            star: vec![0; n],
            velocity_divergence: vec![0.0; n],
            neighbour_count: vec![0; n],
        }
    }

    /// A store holding the given positions and masses, every other field zeroed.
    pub fn from_positions_masses(position: Vec<Vec3>, mass: Vec<f64>) -> Result<Self> {
        if mass.len() != position.len() {
            return Err(Error::LengthMismatch {
                what: "mass",
                found: mass.len(),
                expected: position.len(),
            });
        }
        let mut p = Particles::zeroed(position.len());
        p.position = position;
        p.mass = mass;
        Ok(p)
    }

    /// Appends every particle of `other` (all fields), after this store's particles.
    pub fn append(&mut self, other: Particles) {
        self.position.extend(other.position);
        self.velocity.extend(other.velocity);
        self.acceleration.extend(other.acceleration);
        self.mass.extend(other.mass);
        self.smoothing_length.extend(other.smoothing_length);
        self.density.extend(other.density);
        self.internal_energy.extend(other.internal_energy);
        self.internal_energy_rate.extend(other.internal_energy_rate);
        self.potential.extend(other.potential);
        self.mean_molecular_weight
            .extend(other.mean_molecular_weight);
        self.star.extend(other.star);
        self.velocity_divergence.extend(other.velocity_divergence);
        self.neighbour_count.extend(other.neighbour_count);
    }

    /// Number of particles.
    pub fn len(&self) -> usize {
        self.position.len()
    }

    /// True when there are no particles.
    pub fn is_empty(&self) -> bool {
        self.position.is_empty()
    }

    /// Checks that every field has [`len`](Self::len) entries.
    pub fn check_lengths(&self) -> Result<()> {
        let n = self.len();
        let lens: [(&'static str, usize); 12] = [
            ("velocity", self.velocity.len()),
            ("acceleration", self.acceleration.len()),
            ("mass", self.mass.len()),
            ("smoothing_length", self.smoothing_length.len()),
            ("density", self.density.len()),
            ("internal_energy", self.internal_energy.len()),
            ("internal_energy_rate", self.internal_energy_rate.len()),
            ("potential", self.potential.len()),
            ("mean_molecular_weight", self.mean_molecular_weight.len()),
            ("star", self.star.len()),
            ("velocity_divergence", self.velocity_divergence.len()),
            ("neighbour_count", self.neighbour_count.len()),
        ];
        for (what, found) in lens {
            if found != n {
                return Err(Error::LengthMismatch {
                    what,
                    found,
                    expected: n,
                });
            }
        }
        Ok(())
    }

    /// Checks the values the density engine relies on: finite positions within
    /// ±[`MAX_COORDINATE`], finite masses > 0, and, when `need_h` is set, finite smoothing lengths
    /// > 0. The error names the first bad particle.
    pub fn validate(&self, need_h: bool) -> Result<()> {
        self.check_lengths()?;
        check_positions(&self.position)?;
        for (i, &m) in self.mass.iter().enumerate() {
            if !m.is_finite() {
                return Err(Error::InvalidParticle {
                    index: i,
                    field: "m",
                    value: m,
                    reason: "not a finite number",
                });
            }
            if m <= 0.0 {
                return Err(Error::InvalidParticle {
                    index: i,
                    field: "m",
                    value: m,
                    reason: "mass must be > 0",
                });
            }
        }
        if need_h {
            for (i, &h) in self.smoothing_length.iter().enumerate() {
                if !h.is_finite() {
                    return Err(Error::InvalidParticle {
                        index: i,
                        field: "h",
                        value: h,
                        reason: "not a finite number",
                    });
                }
                if h <= 0.0 {
                    return Err(Error::InvalidParticle {
                        index: i,
                        field: "h",
                        value: h,
                        reason: "smoothing length must be > 0",
                    });
                }
            }
        }
        Ok(())
    }

    /// Checks what a run needs of its initial state beyond [`Particles::validate`] (without h):
    /// finite velocities and a finite internal energy u ≥ 0. The error names the first bad
    /// particle.
    pub fn validate_for_run(&self) -> Result<()> {
        self.validate(false)?;
        for (i, v) in self.velocity.iter().enumerate() {
            for (k, name) in ["vx", "vy", "vz"].into_iter().enumerate() {
                if !v[k].is_finite() {
                    return Err(Error::InvalidParticle {
                        index: i,
                        field: name,
                        value: v[k],
                        reason: "not a finite number",
                    });
                }
            }
        }
        for (i, &u) in self.internal_energy.iter().enumerate() {
            if !(u.is_finite() && u >= 0.0) {
                return Err(Error::InvalidParticle {
                    index: i,
                    field: "u",
                    value: u,
                    reason: "internal energy must be finite and ≥ 0",
                });
            }
        }
        Ok(())
    }
}

/// The largest |coordinate| accepted: squared distances of points within ±10¹⁵⁰ (at most
/// 3·(2·10¹⁵⁰)² ≈ 10³⁰¹) stay finite in f64, so every r², kernel argument and 1/r³ of the
/// engines can be formed; a coordinate beyond it is rejected rather than left to overflow.
pub const MAX_COORDINATE: f64 = 1e150;

/// Checks that every coordinate is finite and within ±[`MAX_COORDINATE`]; the error names the
/// first bad particle (0-based) and axis.
pub fn check_positions(position: &[Vec3]) -> Result<()> {
    for (i, p) in position.iter().enumerate() {
        for (k, name) in ["x", "y", "z"].into_iter().enumerate() {
            if !p[k].is_finite() {
                return Err(Error::InvalidParticle {
                    index: i,
                    field: name,
                    value: p[k],
                    reason: "not a finite number",
                });
            }
            if p[k].abs() > MAX_COORDINATE {
                return Err(Error::InvalidParticle {
                    index: i,
                    field: name,
                    value: p[k],
                    reason: "coordinate beyond ±1e150: squared distances would overflow",
                });
            }
        }
    }
    Ok(())
}

/// Checks that a computed output column is finite everywhere; the error
/// ([`Error::NonFinite`]) names the first bad particle, the field and `cause`, what produced it.
pub fn check_finite(field: &'static str, values: &[f64], cause: &'static str) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(Error::NonFinite {
            index,
            field,
            value: values[index],
            cause,
        }),
        None => Ok(()),
    }
}

/// [`check_finite`] for a column of vectors; `fields` names the three components.
pub fn check_finite_vectors(
    fields: [&'static str; 3],
    values: &[Vec3],
    cause: &'static str,
) -> Result<()> {
    for (index, v) in values.iter().enumerate() {
        for k in 0..3 {
            if !v[k].is_finite() {
                return Err(Error::NonFinite {
                    index,
                    field: fields[k],
                    value: v[k],
                    cause,
                });
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validate_names_bad_particle() {
        let mut p =
            Particles::from_positions_masses(vec![[0.0; 3], [1.0, 0.0, 0.0]], vec![1.0, 1.0])
                .unwrap();
        assert!(p.validate(false).is_ok());
        assert!(matches!(
            p.validate(true),
            Err(Error::InvalidParticle {
                index: 0,
                field: "h",
                ..
            })
        ));
        p.mass[1] = -1.0;
        assert!(matches!(
            p.validate(false),
            Err(Error::InvalidParticle {
                index: 1,
                field: "m",
                ..
            })
        ));
        p.mass[1] = 1.0;
        p.position[1][2] = f64::NAN;
        assert!(matches!(
            p.validate(false),
            Err(Error::InvalidParticle {
                index: 1,
                field: "z",
                ..
            })
        ));
    }

    #[test]
    fn coordinates_beyond_the_bound_and_non_finite_outputs_are_named() {
        let mut p =
            Particles::from_positions_masses(vec![[0.0; 3], [1.0, 0.0, 0.0]], vec![1.0, 1.0])
                .unwrap();
        p.position[1][1] = -MAX_COORDINATE;
        assert!(p.validate(false).is_ok(), "the bound itself is accepted");
        p.position[1][1] = -2.0 * MAX_COORDINATE;
        let e = p.validate(false).unwrap_err();
        assert!(matches!(
            e,
            Error::InvalidParticle {
                index: 1,
                field: "y",
                ..
            }
        ));
        assert!(e.to_string().contains("y = -2e150"), "{e}");
        // The largest squared distance within the bound is finite.
        let d = 2.0 * MAX_COORDINATE;
        assert!((3.0 * d * d).is_finite());
        assert!(check_finite("rho", &[1.0, 2.0], "test").is_ok());
        let e = check_finite("rho", &[1.0, f64::INFINITY], "the sum").unwrap_err();
        assert!(matches!(
            e,
            Error::NonFinite {
                index: 1,
                field: "rho",
                ..
            }
        ));
        assert!(e.to_string().contains("rho = inf") && e.to_string().contains("the sum"));
        let e = check_finite_vectors(["ax", "ay", "az"], &[[0.0; 3], [0.0, 0.0, f64::NAN]], "g")
            .unwrap_err();
        assert!(matches!(
            e,
            Error::NonFinite {
                index: 1,
                field: "az",
                ..
            }
        ));
        p.position[1][1] = 0.0;
        p.velocity[0][2] = f64::NAN;
        assert!(p.validate(false).is_ok());
        assert!(matches!(
            p.validate_for_run(),
            Err(Error::InvalidParticle {
                index: 0,
                field: "vz",
                ..
            })
        ));
    }

    #[test]
    fn append_keeps_every_field() {
        let mut a = Particles::zeroed(2);
        let mut b = Particles::zeroed(3);
        b.star.fill(7);
        b.neighbour_count.fill(5);
        b.internal_energy.fill(2.0);
        a.append(b);
        assert_eq!(a.len(), 5);
        assert!(a.check_lengths().is_ok());
        assert_eq!(a.star, vec![0, 0, 7, 7, 7]);
        assert_eq!(a.internal_energy[4], 2.0);
    }

    #[test]
    fn lengths_checked() {
        let mut p = Particles::zeroed(3);
        assert!(p.check_lengths().is_ok());
        p.density.pop();
        assert!(matches!(
            p.check_lengths(),
            Err(Error::LengthMismatch {
                what: "density",
                found: 2,
                expected: 3
            })
        ));
    }
}
