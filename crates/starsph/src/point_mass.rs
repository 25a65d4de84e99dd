//! Point masses: particles that are only a mass (a neutron star, a black hole, the degenerate
//! core of a giant). They feel and exert gravity, softened by the kernel law with their own
//! softening length, and take no part in the density, pressure or energy equations. StarSmasher
//! stores them among the gas particles with u = 0 (and their softening as h); Phantom calls
//! them sink particles.
//!
//! Struct-of-arrays like [`crate::particles::Particles`], all fields of length
//! [`PointMasses::len`]. Units are code units (G = 1, M☉, R☉ for stellar runs).

use crate::error::{Error, Result};
use crate::math::Vec3;

/// The point masses of a run.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PointMasses {
    /// Positions.
    pub position: Vec<Vec3>,
    /// Velocities.
    pub velocity: Vec<Vec3>,
    /// Accelerations of the current state.
    pub acceleration: Vec<Vec3>,
    /// Masses (what an accretion adds included).
    pub mass: Vec<f64>,
    /// The softening length ε: the kernel's h of the point mass (support 2ε), written as `hp` in a
    /// StarSmasher snapshot.
    pub softening: Vec<f64>,
    /// The accretion radius (0: the point mass accretes nothing).
    pub accretion_radius: Vec<f64>,
    /// Gravitational potential per unit mass.
    pub potential: Vec<f64>,
    /// The star tag (`cc`) written with it.
    pub star: Vec<i32>,
    /// Gas mass absorbed so far.
    pub accreted_mass: Vec<f64>,
    /// Gas particles absorbed so far.
    pub accreted_count: Vec<u64>,
}

impl PointMasses {
    /// No point masses.
    pub fn new() -> Self {
        Self::default()
    }

    /// Appends one point mass at `position` with `velocity`, `mass` and softening `softening`
    /// (no accretion radius, star tag 0, nothing accreted).
    pub fn push(&mut self, position: Vec3, velocity: Vec3, mass: f64, softening: f64) {
        self.position.push(position);
        self.velocity.push(velocity);
        self.acceleration.push([0.0; 3]);
        self.mass.push(mass);
        self.softening.push(softening);
        self.accretion_radius.push(0.0);
        self.potential.push(0.0);
        self.star.push(0);
        self.accreted_mass.push(0.0);
        self.accreted_count.push(0);
    }

    /// Appends every point mass of `other` after these.
    pub fn append(&mut self, other: PointMasses) {
        self.position.extend(other.position);
        self.velocity.extend(other.velocity);
        self.acceleration.extend(other.acceleration);
        self.mass.extend(other.mass);
        self.softening.extend(other.softening);
        self.accretion_radius.extend(other.accretion_radius);
        self.potential.extend(other.potential);
        self.star.extend(other.star);
        self.accreted_mass.extend(other.accreted_mass);
        self.accreted_count.extend(other.accreted_count);
    }

    /// Number of point masses.
    pub fn len(&self) -> usize {
        self.position.len()
    }

    /// True when there are none.
    pub fn is_empty(&self) -> bool {
        self.position.is_empty()
    }

    /// Checks that every field has [`len`](Self::len) entries.
    pub fn check_lengths(&self) -> Result<()> {
        crate::error::check_lengths(
            self.len(),
            &[
                ("point mass velocity", self.velocity.len()),
                ("point mass acceleration", self.acceleration.len()),
                ("point mass mass", self.mass.len()),
                ("point mass softening", self.softening.len()),
                ("point mass accretion_radius", self.accretion_radius.len()),
                ("point mass potential", self.potential.len()),
                ("point mass star", self.star.len()),
                ("point mass accreted_mass", self.accreted_mass.len()),
                ("point mass accreted_count", self.accreted_count.len()),
            ],
        )
    }

    /// Checks what a run needs: finite positions and velocities, finite masses > 0, finite
    /// softening lengths > 0 and finite accretion radii ≥ 0. The error names the first bad point
    /// mass by its index among the point masses.
    pub fn validate(&self) -> Result<()> {
        self.check_lengths()?;
        let bad = |index: usize, field: &'static str, value: f64, reason: &'static str| {
            Err(Error::InvalidPointMass {
                index,
                field,
                value,
                reason,
            })
        };
        for i in 0..self.len() {
            for (k, name) in ["x", "y", "z"].into_iter().enumerate() {
                if !self.position[i][k].is_finite() {
                    return bad(i, name, self.position[i][k], "not a finite number");
                }
            }
            for (k, name) in ["vx", "vy", "vz"].into_iter().enumerate() {
                if !self.velocity[i][k].is_finite() {
                    return bad(i, name, self.velocity[i][k], "not a finite number");
                }
            }
            let m = self.mass[i];
            if !(m.is_finite() && m > 0.0) {
                return bad(i, "m", m, "mass must be finite and > 0");
            }
            let eps = self.softening[i];
            if !(eps.is_finite() && eps > 0.0) {
                return bad(i, "h", eps, "softening length must be finite and > 0");
            }
            let r = self.accretion_radius[i];
            if !(r.is_finite() && r >= 0.0) {
                return bad(
                    i,
                    "accretion_radius",
                    r,
                    "accretion radius must be finite and ≥ 0",
                );
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validate_names_the_first_bad_point_mass_and_field() {
        let mut pm = PointMasses::new();
        pm.push([0.0; 3], [0.0; 3], 1.0, 0.1);
        pm.push([1.0, 0.0, 0.0], [0.0; 3], 2.0, 0.1);
        assert!(pm.validate().is_ok());
        pm.softening[1] = -0.5;
        match pm.validate() {
            Err(Error::InvalidPointMass { index, field, .. }) => {
                assert_eq!((index, field), (1, "h"));
            }
            other => panic!("expected InvalidPointMass, got {other:?}"),
        }
        pm.softening[1] = 0.1;
        pm.mass[0] = f64::NAN;
        assert!(matches!(
            pm.validate(),
            Err(Error::InvalidPointMass {
                index: 0,
                field: "m",
                ..
            })
        ));
    }

    #[test]
    fn a_column_of_another_length_is_an_error() {
        let mut pm = PointMasses::new();
        pm.push([0.0; 3], [0.0; 3], 1.0, 0.1);
        pm.star.push(3);
        assert!(matches!(
            pm.check_lengths(),
            Err(Error::LengthMismatch {
                found: 2,
                expected: 1,
                ..
            })
        ));
    }
}
