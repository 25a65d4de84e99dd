//! Point masses: particles that are only a mass (a neutron star, a black hole, the degenerate
//! core of a giant). They feel and exert gravity, softened by the kernel law with their own
//! softening length, and take no part in the density, pressure or energy equations. StarSmasher
//! stores them among the gas particles with u = 0 (and their softening as h); Phantom calls
//! them sink particles.
//!
//! Struct-of-arrays like [`crate::particles::Particles`], all fields of length
//! [`PointMasses::len`]. Units are code units (G = 1, M☉, R☉ for stellar runs).

use crate::error::{Error, Result};
use crate::math::{norm2, Vec3};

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
    /// Spin angular momentum: the orbital angular momentum, about the point mass, of the gas it
    /// has absorbed (and any given at the start).
    pub spin: Vec<Vec3>,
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
        self.spin.push([0.0; 3]);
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
        self.spin.extend(other.spin);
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
                ("point mass spin", self.spin.len()),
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

/// The point mass that absorbs a gas particle at `x` with velocity `v`, if any: among the point
/// masses k whose accretion radius holds it (|x − x_k| < r_acc,k) and to which it is bound (specific
/// orbital energy e = ½|v − v_k|² − G m_k / |x − x_k| < 0), the most bound (smallest e; the lower
/// index among equals). G = `g`.
pub fn accretor(pm: &PointMasses, g: f64, x: &Vec3, v: &Vec3) -> Option<usize> {
    let mut best: Option<(usize, f64)> = None;
    for k in 0..pm.len() {
        let ra = pm.accretion_radius[k];
        if !(ra > 0.0) {
            continue;
        }
        let d = sub(x, &pm.position[k]);
        let r2 = norm2(&d);
        if !(r2 < ra * ra) {
            continue;
        }
        let dv = sub(v, &pm.velocity[k]);
        let e = 0.5 * norm2(&dv) - g * pm.mass[k] / r2.sqrt();
        if e < 0.0 && best.is_none_or(|(_, b)| e < b) {
            best = Some((k, e));
        }
    }
    best.map(|(k, _)| k)
}

/// Point mass `k` absorbs a gas particle of mass `m`, position `x` and velocity `v`: its mass
/// becomes M = m_k + m, its position and velocity those of the centre of mass of both, and the
/// orbital angular momentum of the pair about its centre of mass, μ (x − x_k) × (v − v_k) with
/// μ = m m_k / M, joins its spin. Since m_k x_k × v_k + m x × v = M X × V + μ (x − x_k) × (v − v_k),
/// the mass, the momentum and the angular momentum (orbital plus spin) are conserved to round-off.
/// The accreted mass and count are recorded.
pub fn absorb(pm: &mut PointMasses, k: usize, m: f64, x: &Vec3, v: &Vec3) {
    let mk = pm.mass[k];
    let total = mk + m;
    let mu = m * mk / total;
    let d = sub(x, &pm.position[k]);
    let dv = sub(v, &pm.velocity[k]);
    let l = cross(&d, &dv);
    for c in 0..3 {
        pm.spin[k][c] += mu * l[c];
        pm.position[k][c] = (mk * pm.position[k][c] + m * x[c]) / total;
        pm.velocity[k][c] = (mk * pm.velocity[k][c] + m * v[c]) / total;
    }
    pm.mass[k] = total;
    pm.accreted_mass[k] += m;
    pm.accreted_count[k] += 1;
}

fn sub(a: &Vec3, b: &Vec3) -> Vec3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn cross(a: &Vec3, b: &Vec3) -> Vec3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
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
    fn absorption_conserves_mass_momentum_and_angular_momentum() {
        let mut pm = PointMasses::new();
        pm.push([0.1, -0.2, 0.3], [0.01, 0.02, -0.03], 1.3, 0.05);
        pm.accretion_radius[0] = 0.5;
        let (m, x, v) = (0.01, [0.3, -0.1, 0.25], [-0.2, 0.4, 0.1]);
        let totals = |pm: &PointMasses, gas: Option<(f64, Vec3, Vec3)>| {
            let mut mass = pm.mass[0];
            let mut p: Vec3 = std::array::from_fn(|c| pm.mass[0] * pm.velocity[0][c]);
            let lx = cross(&pm.position[0], &pm.velocity[0]);
            let mut l: Vec3 = std::array::from_fn(|c| pm.mass[0] * lx[c] + pm.spin[0][c]);
            if let Some((m, x, v)) = gas {
                mass += m;
                let lg = cross(&x, &v);
                for c in 0..3 {
                    p[c] += m * v[c];
                    l[c] += m * lg[c];
                }
            }
            (mass, p, l)
        };
        let before = totals(&pm, Some((m, x, v)));
        assert_eq!(accretor(&pm, 1.0, &x, &v), Some(0));
        absorb(&mut pm, 0, m, &x, &v);
        let after = totals(&pm, None);
        // Round-off: a few ulps of the largest term of each sum (the terms are O(1) here).
        let tol = 16.0 * f64::EPSILON;
        assert!((before.0 - after.0).abs() <= tol);
        for c in 0..3 {
            assert!((before.1[c] - after.1[c]).abs() <= tol, "p{c}");
            assert!((before.2[c] - after.2[c]).abs() <= tol, "l{c}");
        }
        assert_eq!((pm.accreted_count[0], pm.accreted_mass[0]), (1, m));
        // Unbound (fast) or outside the radius: not absorbed.
        assert_eq!(accretor(&pm, 1.0, &x, &[10.0, 0.0, 0.0]), None);
        assert_eq!(accretor(&pm, 1.0, &[2.0, 0.0, 0.0], &v), None);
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
