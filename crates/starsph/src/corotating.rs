//! Relaxation in a rotating frame: a binary in corotation and a star in rigid rotation.
//!
//! In the frame rotating about the z axis at angular velocity Ω, a particle at rest feels the
//! centrifugal acceleration Ω² (x − X, y − Y, 0) about the axis through (X, Y); with the drag of
//! the relaxation the particles settle where gravity, pressure and the centrifugal force balance,
//! and switching to the inertial frame gives each the velocity v = Ω ẑ × (r − X) of a rigid
//! rotation. No Coriolis term is applied: the drag keeps the velocities in the rotating frame
//! near zero (StarSmasher's nrelax = 2).
//!
//! Two frames ([`Frame`]):
//!
//! * **Corotating** (a binary; Rasio & Shapiro 1994, ApJ 432, 242, §2; Lombardi et al. 2011,
//!   ApJ 737, 49, for StarSmasher's nrelax = 2): Ω is recomputed at every rate evaluation so that
//!   the net force of gravity and pressure on each star's centre of mass is balanced by the
//!   centrifugal force on it. With the stars' centres of mass on the x axis (the set-up holds
//!   them there, [`hold_centres`]), star s of mass M_s at x_s − X feels the mean acceleration
//!   A_s (its Σ m a / M_s); balance of the x components, A_s,x + Ω² (x_s − X) = 0, over all the
//!   stars in the least-squares sense weighted by M_s gives
//!   Ω² = −Σ_s M_s (x_s − X) A_s,x / Σ_s M_s (x_s − X)² ([`omega_squared`]); for two stars it
//!   is exact, since M₁ A₁ = −M₂ A₂ (the internal forces cancel) and M₁ (x₁ − X) = −M₂ (x₂ − X).
//!   (StarSmasher's `getomega2` sums over all particles, −Σ m (x a_x + y a_y)/Σ m (x² + y²),
//!   which also weighs the forces inside each star; the centre-of-mass form used here is the
//!   balance the relaxation aims at.) For two point masses it is Kepler's third law,
//!   Ω² = G (M₁ + M₂) / a³. The axis (X, Y) is the centre of mass of all the particles.
//! * **Spin** (a single star in rigid rotation, StarSmasher's `omega_spin`): Ω is given, the axis
//!   passes through the centre of mass of all the particles.
//!
//! Stars are told apart by the particles' `star` field.
//!
//! Dependencies: [`error`](crate::error), [`math`](crate::math), [`particles`](crate::particles).

use crate::error::{Error, Result};
use crate::math::Vec3;
use crate::particles::Particles;
use std::collections::BTreeMap;

/// The frame a relaxation runs in.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum Frame {
    /// The inertial frame: drag only (StarSmasher's nrelax = 1).
    #[default]
    Inertial,
    /// A frame rotating at the given Ω about the z axis through the centre of mass: a star
    /// relaxed to rigid rotation (StarSmasher's `omega_spin`).
    Spin {
        /// Ω (code units; > 0 counter-clockwise seen from +z).
        omega: f64,
    },
    /// The corotating frame of a binary, Ω² recomputed at every rate evaluation from the forces
    /// on the stars' centres of mass (module docs; StarSmasher's nrelax = 2).
    Corotating {
        /// Ω² of the last rate evaluation (0 before the first).
        omega_squared: f64,
    },
}

/// One star's mass, centre of mass and mean acceleration Σ m a / M.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StarCentre {
    /// The `star` tag of its particles.
    pub star: i32,
    /// Total mass M_s.
    pub mass: f64,
    /// Centre of mass.
    pub position: Vec3,
    /// Mass-weighted mean acceleration (the net force on the star per unit mass).
    pub acceleration: Vec3,
}

/// The centres of the stars (by `star` tag, in increasing tag order) of particles of masses
/// `mass` at `position` with accelerations `acceleration`.
pub fn star_centres(
    star: &[i32],
    mass: &[f64],
    position: &[Vec3],
    acceleration: &[Vec3],
) -> Vec<StarCentre> {
    let mut sums: BTreeMap<i32, (f64, Vec3, Vec3)> = BTreeMap::new();
    for i in 0..mass.len() {
        let e = sums.entry(star[i]).or_insert((0.0, [0.0; 3], [0.0; 3]));
        e.0 += mass[i];
        for k in 0..3 {
            e.1[k] += mass[i] * position[i][k];
            e.2[k] += mass[i] * acceleration[i][k];
        }
    }
    sums.into_iter()
        .map(|(s, (m, x, a))| StarCentre {
            star: s,
            mass: m,
            position: x.map(|c| c / m),
            acceleration: a.map(|c| c / m),
        })
        .collect()
}

/// Centre of mass of the stars of `centres`.
pub fn system_centre(centres: &[StarCentre]) -> Vec3 {
    let m: f64 = centres.iter().map(|c| c.mass).sum();
    let mut x = [0.0; 3];
    for c in centres {
        for k in 0..3 {
            x[k] += c.mass * c.position[k];
        }
    }
    x.map(|v| v / m)
}

/// Ω² that balances the x components of the net forces on the stars' centres of mass by the
/// centrifugal force about the system's centre of mass (module docs):
/// Ω² = −Σ_s M_s (x_s − X) A_s,x / Σ_s M_s (x_s − X)².
///
/// # Errors
/// [`Error::InvalidParameter`] naming `separation` when fewer than two stars are given, when their
/// centres share one x (Σ M_s (x_s − X)² = 0), or when the forces push them apart (Ω² ≤ 0 or not
/// finite): no corotating frame holds them.
pub fn omega_squared(centres: &[StarCentre]) -> Result<f64> {
    let bad = |message: String| Error::InvalidParameter {
        name: "separation".into(),
        message,
    };
    if centres.len() < 2 {
        return Err(bad(format!(
            "a corotating frame needs two stars (particles of two `star` tags), got {}",
            centres.len()
        )));
    }
    let x0 = system_centre(centres)[0];
    let (mut num, mut den) = (0.0, 0.0);
    for c in centres {
        let dx = c.position[0] - x0;
        num -= c.mass * dx * c.acceleration[0];
        den += c.mass * dx * dx;
    }
    if !(den > 0.0) {
        return Err(bad(
            "the stars' centres of mass share one x: no axis to rotate about".into(),
        ));
    }
    let w2 = num / den;
    if !(w2.is_finite() && w2 > 0.0) {
        return Err(bad(format!(
            "the net force does not hold the stars together (Ω² = {w2:e}): no corotating frame"
        )));
    }
    Ok(w2)
}

/// Adds the centrifugal acceleration Ω² (x − X, y − Y, 0) about the axis through `centre` to
/// each of `acceleration`.
pub fn add_centrifugal(
    omega_squared: f64,
    centre: Vec3,
    position: &[Vec3],
    acceleration: &mut [Vec3],
) {
    for (a, x) in acceleration.iter_mut().zip(position) {
        a[0] += omega_squared * (x[0] - centre[0]);
        a[1] += omega_squared * (x[1] - centre[1]);
    }
}

/// The acceleration of `frame` added to `acceleration` (gravity and pressure on entry), for
/// particles tagged `star` of masses `mass` at `position`. [`Frame::Corotating`] first takes
/// its Ω² from these accelerations ([`omega_squared`]) and keeps it; [`Frame::Inertial`] adds
/// nothing.
///
/// # Errors
/// Those of [`omega_squared`].
pub fn add_frame_acceleration(
    frame: &mut Frame,
    star: &[i32],
    mass: &[f64],
    position: &[Vec3],
    acceleration: &mut [Vec3],
) -> Result<()> {
    let (w2, centre) = match frame {
        Frame::Inertial => return Ok(()),
        Frame::Spin { omega } => (*omega * *omega, mass_centre(mass, position)),
        Frame::Corotating { omega_squared: w2 } => {
            let c = star_centres(star, mass, position, acceleration);
            *w2 = omega_squared(&c)?;
            (*w2, system_centre(&c))
        }
    };
    add_centrifugal(w2, centre, position, acceleration);
    Ok(())
}

/// Moves each star rigidly so that its centre of mass is at (x_s, 0, 0), x_s its entry of
/// `targets` (by `star` tag), and removes its mean velocity: the centres are held on the x axis
/// at their places while the binary relaxes (StarSmasher's `cmadj`). A star without an entry
/// is left alone.
pub fn hold_centres(p: &mut Particles, targets: &[(i32, f64)]) {
    let zero = vec![[0.0; 3]; p.len()];
    let at = star_centres(&p.star, &p.mass, &p.position, &zero);
    let mv = star_centres(&p.star, &p.mass, &p.velocity, &zero);
    let mut shift: BTreeMap<i32, (Vec3, Vec3)> = BTreeMap::new();
    for &(s, x) in targets {
        if let Some(k) = at.iter().position(|c| c.star == s) {
            let (c, v) = (at[k].position, mv[k].position);
            shift.insert(s, ([x - c[0], -c[1], -c[2]], v.map(|w| -w)));
        }
    }
    for i in 0..p.len() {
        if let Some((dx, dv)) = shift.get(&p.star[i]) {
            for k in 0..3 {
                p.position[i][k] += dx[k];
                p.velocity[i][k] += dv[k];
            }
        }
    }
}

/// Centre of mass of all of `p`'s particles.
pub fn centre_of_mass(p: &Particles) -> Vec3 {
    mass_centre(&p.mass, &p.position)
}

/// Σ m x / Σ m of particles of masses `mass` at `position`.
fn mass_centre(mass: &[f64], position: &[Vec3]) -> Vec3 {
    let mut m = 0.0;
    let mut x = [0.0; 3];
    for (mi, xi) in mass.iter().zip(position) {
        m += mi;
        for k in 0..3 {
            x[k] += mi * xi[k];
        }
    }
    x.map(|c| c / m)
}

/// Sets each velocity to the rigid rotation v = Ω ẑ × (r − c) about the axis through `centre`:
/// the switch from the rotating frame to the inertial one.
pub fn set_rigid_rotation(p: &mut Particles, omega: f64, centre: Vec3) {
    for (v, x) in p.velocity.iter_mut().zip(&p.position) {
        *v = [-omega * (x[1] - centre[1]), omega * (x[0] - centre[0]), 0.0];
    }
}

/// Adds the rigid rotation Ω ẑ × (r − c) about the axis through `centre` to each velocity.
pub fn add_rigid_rotation(p: &mut Particles, omega: f64, centre: Vec3) {
    for (v, x) in p.velocity.iter_mut().zip(&p.position) {
        v[0] -= omega * (x[1] - centre[1]);
        v[1] += omega * (x[0] - centre[0]);
    }
}

/// The moment of inertia about the z axis through `centre`, Σ m ((x − X)² + (y − Y)²).
pub fn moment_of_inertia_z(p: &Particles, centre: Vec3) -> f64 {
    p.position
        .iter()
        .zip(&p.mass)
        .map(|(x, m)| m * ((x[0] - centre[0]).powi(2) + (x[1] - centre[1]).powi(2)))
        .sum()
}

/// The z component of the angular momentum about `centre`, Σ m ((x − X) v_y − (y − Y) v_x).
pub fn angular_momentum_z(p: &Particles, centre: Vec3) -> f64 {
    p.position
        .iter()
        .zip(&p.velocity)
        .zip(&p.mass)
        .map(|((x, v), m)| m * ((x[0] - centre[0]) * v[1] - (x[1] - centre[1]) * v[0]))
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn two_points(m1: f64, m2: f64, a: f64, g: f64) -> Particles {
        // Two point-like stars on the x axis about their centre of mass, with their mutual
        // Newtonian accelerations.
        let mut p = Particles::zeroed(2);
        let m = m1 + m2;
        p.mass = vec![m1, m2];
        p.position = vec![
            [-m2 / m * a + 0.3, 0.7, -0.2],
            [m1 / m * a + 0.3, 0.7, -0.2],
        ];
        p.acceleration = vec![[g * m2 / (a * a), 0.0, 0.0], [-g * m1 / (a * a), 0.0, 0.0]];
        p.star = vec![1, 2];
        p
    }

    /// Two point masses: Ω² = G (M₁ + M₂)/a³ (Kepler's third law), to round-off (a few ulps
    /// from the sums; 1e-14 relative), and the centrifugal force then cancels the net force on
    /// each exactly as well.
    #[test]
    fn two_point_masses_give_keplers_third_law() {
        for (m1, m2, a, g) in [
            (1.0, 1.0, 4.0, 1.0),
            (0.7, 0.2, 2.5, 1.0),
            (3.0, 1.0, 10.0, 2.0),
        ] {
            let mut p = two_points(m1, m2, a, g);
            let mut frame = Frame::Corotating { omega_squared: 0.0 };
            add_frame_acceleration(
                &mut frame,
                &p.star,
                &p.mass,
                &p.position,
                &mut p.acceleration,
            )
            .unwrap();
            let Frame::Corotating { omega_squared: w2 } = frame else {
                unreachable!()
            };
            let kepler = g * (m1 + m2) / a.powi(3);
            assert!((w2 / kepler - 1.0).abs() < 1e-14, "{w2} vs {kepler}");
            for a in &p.acceleration {
                assert!(a[0].abs() < 1e-14 * g * (m1 + m2), "{a:?}");
            }
        }
    }

    #[test]
    fn frames_that_cannot_hold_the_stars_are_errors() {
        let mut p = two_points(1.0, 1.0, 4.0, 1.0);
        // Forces pushing the stars apart.
        for a in &mut p.acceleration {
            a[0] = -a[0];
        }
        let centres = star_centres(&p.star, &p.mass, &p.position, &p.acceleration);
        assert!(
            matches!(omega_squared(&centres), Err(Error::InvalidParameter { name, .. }) if name == "separation")
        );
        // One star only.
        p.star = vec![1, 1];
        let centres = star_centres(&p.star, &p.mass, &p.position, &p.acceleration);
        assert!(matches!(
            omega_squared(&centres),
            Err(Error::InvalidParameter { .. })
        ));
    }

    /// Holding the centres moves each star rigidly onto its place on the x axis and stops it;
    /// the rigid rotation then has L_z = I Ω (to round-off) and no net momentum.
    #[test]
    fn held_centres_and_rigid_rotation() {
        let mut p = Particles::zeroed(4);
        p.mass = vec![1.0, 1.0, 0.5, 0.5];
        p.position = vec![
            [-1.0, 0.5, 0.1],
            [-2.0, 0.3, 0.1],
            [1.0, 0.2, 0.0],
            [3.0, -0.4, 0.2],
        ];
        p.velocity = vec![
            [1.0, 0.0, 0.0],
            [0.0, 2.0, 0.0],
            [0.0, 0.0, 1.0],
            [0.5, 0.5, 0.5],
        ];
        p.star = vec![1, 1, 2, 2];
        hold_centres(&mut p, &[(1, -1.0), (2, 2.0)]);
        let zero = vec![[0.0; 3]; 4];
        let c = star_centres(&p.star, &p.mass, &p.position, &zero);
        let v = star_centres(&p.star, &p.mass, &p.velocity, &zero);
        for (ci, want) in c.iter().zip([[-1.0, 0.0, 0.0], [2.0, 0.0, 0.0]]) {
            for k in 0..3 {
                assert!((ci.position[k] - want[k]).abs() < 1e-15, "{ci:?}");
            }
        }
        assert!(v.iter().all(|s| s.position.iter().all(|w| w.abs() < 1e-15)));
        // Separations inside a star are kept.
        assert!((p.position[0][0] - p.position[1][0] - 1.0).abs() < 1e-15);
        let centre = centre_of_mass(&p);
        set_rigid_rotation(&mut p, 0.3, centre);
        let (l, i) = (
            angular_momentum_z(&p, centre),
            moment_of_inertia_z(&p, centre),
        );
        assert!((l - 0.3 * i).abs() < 1e-15 * l.abs(), "{l} {i}");
        let mv = star_centres(&[0; 4], &p.mass, &p.velocity, &zero)[0].position;
        assert!(mv.iter().all(|w| w.abs() < 1e-15), "{mv:?}");
    }
}
