//! A tidal disruption: a star on a parabolic orbit about a point mass (a black hole).
//!
//! The tidal radius of a star of mass M and radius R about a point mass M_h is
//! r_t = R (M_h/M)^{1/3} (Rees 1988, Nature 333, 523), and the penetration factor β = r_t/r_p
//! sets the periastron r_p = r_t/β. The star starts on the incoming branch of the parabola
//! (e = 1) at distance `start` · r_t, by default [`DEFAULT_START`] = 5: the tidal acceleration
//! there is (1/5)³ < 1 % of its value at r_t, where it is comparable to the star's own surface
//! gravity, so the star starts undistorted, and the approach to periastron is short
//! (Guillochon & Ramirez-Ruiz 2013, ApJ 767, 25, likewise start their stars a few tidal radii
//! out).
//!
//! The orbit is the relative orbit of the two-body problem with the total mass M + M_h
//! ([`Orbit::relative_state`]; x–y plane, periastron on +x); the star (its gas and its point
//! masses, such as a softened core, moved rigidly, its own centre of mass and mean velocity
//! removed first) goes to +(M_h/M_tot) r, the point mass to −(M/M_tot) r, so that the centre of
//! mass of the system is at rest at the origin. M is the star's gas and point masses together,
//! R the distance of its outermost gas particle from its centre of mass.
//!
//! The point mass's softening defaults to r_p · [`DEFAULT_SOFTENING_SHARE`] (its force is
//! Newtonian beyond 2ε = r_p/50) and its accretion radius to 0 (none).

use super::collision::{centre_of_mass, relaxed_star, Orbit, PhaseState};
use super::star::StarSpec;
use super::{Demand, SetUp};
use crate::error::{Error, Result};
use crate::math::{norm, Vec3};
use crate::params::{bad, non_negative, positive_above, EosSection, RunParameters};
use crate::particles::Particles;
use crate::point_mass::PointMasses;
use serde::Deserialize;
use std::path::Path;

/// The default start distance, in tidal radii.
pub const DEFAULT_START: f64 = 5.0;

/// The default softening of the point mass, as a share of the periastron.
pub const DEFAULT_SOFTENING_SHARE: f64 = 0.01;

/// The tidal radius r_t = R (M_h/M)^{1/3} of a star of mass `star_mass` and radius `star_radius`
/// about a point mass `hole_mass` (Rees 1988).
pub fn tidal_radius(star_radius: f64, star_mass: f64, hole_mass: f64) -> f64 {
    star_radius * (hole_mass / star_mass).cbrt()
}

/// The point mass of a disruption.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct HoleSpec {
    /// Its mass M_h.
    pub mass: f64,
    /// Its softening length ε (default r_p · [`DEFAULT_SOFTENING_SHARE`]).
    #[serde(default)]
    pub softening: Option<f64>,
    /// Its accretion radius (default 0: none).
    #[serde(default)]
    pub accretion_radius: Option<f64>,
}

impl HoleSpec {
    /// A point mass of mass `mass` with the default softening and no accretion radius.
    pub fn new(mass: f64) -> Self {
        HoleSpec {
            mass,
            softening: None,
            accretion_radius: None,
        }
    }

    /// Checks the values; the errors name `prefix.mass`, `prefix.softening`,
    /// `prefix.accretion_radius` (finite and > 0, > 0, ≥ 0).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming the key.
    pub fn validate(&self, prefix: &str) -> Result<()> {
        positive_above(&format!("{prefix}mass"), self.mass, 0.0)?;
        if let Some(e) = self.softening {
            positive_above(&format!("{prefix}softening"), e, 0.0)?;
        }
        if let Some(r) = self.accretion_radius {
            non_negative(&format!("{prefix}accretion_radius"), r)?;
        }
        Ok(())
    }
}

/// The encounter's scales, as [`star_and_hole`] computed them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Encounter {
    /// The star's mass M (gas and point masses).
    pub star_mass: f64,
    /// The star's radius R (its outermost gas particle from its centre of mass).
    pub star_radius: f64,
    /// The tidal radius r_t.
    pub tidal_radius: f64,
    /// The periastron r_p = r_t/β.
    pub periastron: f64,
    /// The start separation `start` · r_t.
    pub separation: f64,
    /// The point mass's softening length.
    pub softening: f64,
    /// The relative state of the star's centre of mass with respect to the point mass.
    pub relative: PhaseState,
}

/// The star (`gas` and its point masses `star_points`, e.g. a softened core) on a parabolic orbit
/// of penetration factor `beta` about the point mass `hole`, starting `start` tidal radii away,
/// gravitational constant `g` (module docs). Returns the gas, the point masses (the hole first,
/// star tag 0, then the star's, moved with it) and the encounter's scales.
///
/// # Errors
/// [`Error::InvalidParameter`] naming `star` (no gas or no mass), `beta` (not finite and > 0),
/// `start` (not finite, below 1, below the periastron, or inside the star), `point_mass.mass`,
/// `point_mass.softening` or `point_mass.accretion_radius`; [`Error::InvalidPointMass`] for a
/// bad point mass of the star.
pub fn star_and_hole(
    gas: &Particles,
    star_points: &PointMasses,
    hole: &HoleSpec,
    beta: f64,
    start: f64,
    g: f64,
) -> Result<(Particles, PointMasses, Encounter)> {
    gas.check_lengths()?;
    star_points.validate()?;
    hole.validate("point_mass.")?;
    positive_above("beta", beta, 0.0)?;
    positive_above("start", start, 0.0)?;
    positive_above("gravitational_constant", g, 0.0)?;
    let gas_com = centre_of_mass(gas);
    if gas.is_empty() || !(gas_com.mass > 0.0) {
        return Err(bad("star", "the star needs gas of positive mass".into()));
    }
    // The star's centre of mass and mean velocity, gas and point masses together.
    let mut mass = gas_com.mass;
    let mut x: Vec3 = gas_com.position.map(|c| c * gas_com.mass);
    let mut v: Vec3 = gas_com.velocity.map(|c| c * gas_com.mass);
    for i in 0..star_points.len() {
        let m = star_points.mass[i];
        mass += m;
        for k in 0..3 {
            x[k] += m * star_points.position[i][k];
            v[k] += m * star_points.velocity[i][k];
        }
    }
    let (x, v) = (x.map(|c| c / mass), v.map(|c| c / mass));
    let radius = gas
        .position
        .iter()
        .map(|p| norm(&[p[0] - x[0], p[1] - x[1], p[2] - x[2]]))
        .fold(0.0, f64::max);
    let rt = tidal_radius(radius, mass, hole.mass);
    let rp = rt / beta;
    let separation = start * rt;
    if start < 1.0 || separation < rp {
        return Err(bad(
            "start",
            format!("{start} tidal radii: the star must start at least 1 r_t and the periastron r_p = r_t/β = {rp} away"),
        ));
    }
    if separation <= radius {
        return Err(bad(
            "start",
            format!("{start} r_t = {separation} is inside the star (R = {radius}); the point mass must start outside it"),
        ));
    }
    let total = mass + hole.mass;
    let relative = Orbit {
        periastron: rp,
        eccentricity: 1.0,
        separation,
        gravitational_constant: g,
    }
    .relative_state(total)?;
    let (sx, sv) = (hole.mass / total, -mass / total);
    let shift = |p: &mut Vec3, w: &mut Vec3| {
        for k in 0..3 {
            p[k] += sx * relative.position[k] - x[k];
            w[k] += sx * relative.velocity[k] - v[k];
        }
    };
    let mut out = gas.clone();
    for i in 0..out.len() {
        shift(&mut out.position[i], &mut out.velocity[i]);
    }
    let softening = hole.softening.unwrap_or(DEFAULT_SOFTENING_SHARE * rp);
    let mut points = PointMasses::new();
    points.push(
        relative.position.map(|c| sv * c),
        relative.velocity.map(|c| sv * c),
        hole.mass,
        softening,
    );
    points.accretion_radius[0] = hole.accretion_radius.unwrap_or(0.0);
    let mut moved = star_points.clone();
    for i in 0..moved.len() {
        shift(&mut moved.position[i], &mut moved.velocity[i]);
    }
    points.append(moved);
    Ok((
        out,
        points,
        Encounter {
            star_mass: mass,
            star_radius: radius,
            tidal_radius: rt,
            periastron: rp,
            separation,
            softening,
            relative,
        },
    ))
}

/// `kind = "disruption"`: a star (`star`, the keys of `kind = "star"`, optionally relaxed first
/// for `relax_time` dynamical times as a collision's stars are) on a parabolic orbit of
/// penetration factor `beta` about a point mass (`point_mass = { mass = …, softening = …,
/// accretion_radius = … }`), starting `start` tidal radii away; open boundaries, ideal gas,
/// `[gravity]` needed.
///
/// ```toml
/// [initial]
/// kind = "disruption"
/// beta = 1.0
/// start = 5.0                          # r_t
/// point_mass = { mass = 1.0e6 }
/// star = { particles = 20000, profile = { kind = "polytrope", n = 1.5 } }
/// ```
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DisruptionSetup {
    /// The star.
    pub star: StarSpec,
    /// The point mass.
    pub point_mass: HoleSpec,
    /// The penetration factor β = r_t/r_p.
    pub beta: f64,
    /// The start distance in tidal radii.
    #[serde(default = "default_start")]
    pub start: f64,
    /// Dynamical times of relaxation of the star before it is placed (0: none).
    #[serde(default)]
    pub relax_time: f64,
    /// Drag time of the relaxation, in dynamical times.
    #[serde(default = "one")]
    pub damping_time: f64,
}

fn default_start() -> f64 {
    DEFAULT_START
}

fn one() -> f64 {
    1.0
}

/// The key `initial.name` for an error of [`star_and_hole`] that names a bare key.
fn under_initial(e: Error) -> Error {
    match e {
        Error::InvalidParameter { name, message } if !name.starts_with("initial") => {
            Error::InvalidParameter {
                name: format!("initial.{name}"),
                message,
            }
        }
        e => e,
    }
}

impl SetUp for DisruptionSetup {
    fn validate(&self, run: &RunParameters) -> Result<()> {
        self.star.validate("initial.star")?;
        if !matches!(run.eos, EosSection::Ideal { gamma } if gamma == self.star.gamma) {
            return Err(bad(
                "eos.gamma",
                format!(
                    "a disruption needs kind = \"ideal\" with the star's gamma = {}",
                    self.star.gamma
                ),
            ));
        }
        if run.gravity.is_none() {
            return Err(bad(
                "gravity",
                "a disruption needs gravity: add a [gravity] section".into(),
            ));
        }
        self.point_mass.validate("initial.point_mass.")?;
        positive_above("initial.beta", self.beta, 0.0)?;
        if !(self.start.is_finite() && self.start >= 1.0 && self.start * self.beta >= 1.0) {
            return Err(bad(
                "initial.start",
                format!("{}: the star must start at least 1 tidal radius and the periastron (1/β = {} r_t) away", self.start, 1.0 / self.beta),
            ));
        }
        non_negative("initial.relax_time", self.relax_time)?;
        positive_above("initial.damping_time", self.damping_time, 0.0)?;
        Ok(())
    }

    fn demand(&self, _run: &RunParameters) -> Option<Demand> {
        Some(Demand::new(
            "initial.star.particles",
            self.star.particles,
            self.star.particles as f64,
        ))
    }

    /// Refused: a disruption has a point mass, which a store of particles alone cannot hold.
    fn build(&self, _run: &RunParameters, _base: &Path) -> Result<Particles> {
        Err(bad(
            "initial.point_mass",
            "a disruption's point mass needs a run that carries point masses; write the set-up with `starsph setup disruption` for now".into(),
        ))
    }

    fn build_with_point_masses(
        &self,
        run: &RunParameters,
        base: &Path,
    ) -> Result<(Particles, PointMasses)> {
        let (gas, cores) = relaxed_star(
            run,
            &self.star,
            base,
            "initial.star",
            self.relax_time,
            self.damping_time,
        )?;
        let (gas, points, _) = star_and_hole(
            &gas,
            &cores,
            &self.point_mass,
            self.beta,
            self.start,
            run.gravitational_constant(),
        )
        .map_err(under_initial)?;
        Ok((gas, points))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::cross;

    fn blob(n: usize, m: f64) -> Particles {
        let mut p = Particles::zeroed(n);
        for i in 0..n {
            let t = i as f64 / n as f64 * std::f64::consts::TAU;
            p.position[i] = [
                0.5 * t.cos() + 3.0,
                0.5 * t.sin(),
                0.1 * (i % 3) as f64 - 0.1,
            ];
            p.velocity[i] = [1.0, -2.0, 0.5];
            p.mass[i] = m / n as f64;
        }
        p
    }

    /// The star's centre of mass relative to the point mass has periastron r_p = r_t/β and
    /// energy 0 (parabolic) to round-off; the system's centre of mass is at rest at the origin.
    #[test]
    fn the_orbit_is_parabolic_with_periastron_rt_over_beta() {
        let gas = blob(40, 0.8);
        let mut core = PointMasses::new();
        core.push([3.0, 0.0, 0.0], [1.0, -2.0, 0.5], 0.2, 0.05);
        let g = 1.3;
        for (beta, start) in [(1.0, 5.0), (2.5, 3.0), (0.7, 10.0)] {
            let hole = HoleSpec::new(1.0e4);
            let (p, pm, enc) = star_and_hole(&gas, &core, &hole, beta, start, g).unwrap();
            assert_eq!(pm.len(), 2);
            assert_eq!(pm.mass[0], 1.0e4);
            assert!((enc.star_mass - 1.0).abs() < 1e-15);
            // r_t = R (M_h/M)^{1/3}, r_p = r_t/β.
            assert!((enc.tidal_radius / (enc.star_radius * 1.0e4f64.cbrt()) - 1.0).abs() < 1e-14);
            assert!((enc.periastron * beta / enc.tidal_radius - 1.0).abs() < 1e-15);
            // The star's centre of mass (gas + core) relative to the hole.
            let (mut x, mut v, mut m) = ([0.0; 3], [0.0; 3], 0.0);
            for i in 0..p.len() {
                m += p.mass[i];
                for k in 0..3 {
                    x[k] += p.mass[i] * p.position[i][k];
                    v[k] += p.mass[i] * p.velocity[i][k];
                }
            }
            m += pm.mass[1];
            for k in 0..3 {
                x[k] = (x[k] + pm.mass[1] * pm.position[1][k]) / m;
                v[k] = (v[k] + pm.mass[1] * pm.velocity[1][k]) / m;
            }
            let r: Vec3 = std::array::from_fn(|k| x[k] - pm.position[0][k]);
            let w: Vec3 = std::array::from_fn(|k| v[k] - pm.velocity[0][k]);
            let gm = g * (m + pm.mass[0]);
            let energy = 0.5 * (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]) - gm / norm(&r);
            let l = norm(&cross(&r, &w));
            // A parabola: E = 0 and r_p = L²/(2GM).
            assert!(energy.abs() < 1e-12 * gm / norm(&r), "E = {energy}");
            assert!((l * l / (2.0 * gm) / enc.periastron - 1.0).abs() < 1e-12);
            assert!((norm(&r) / (start * enc.tidal_radius) - 1.0).abs() < 1e-12);
            assert!(r[0] * w[0] + r[1] * w[1] + r[2] * w[2] < 0.0, "approaching");
            // The system's centre of mass at rest at the origin.
            let total = m + pm.mass[0];
            for k in 0..3 {
                let c = (m * x[k] + pm.mass[0] * pm.position[0][k]) / total;
                let u = (m * v[k] + pm.mass[0] * pm.velocity[0][k]) / total;
                assert!(c.abs() < 1e-10 && u.abs() < 1e-10, "{c} {u}");
            }
            // The star was moved rigidly: the core keeps its place in the star.
            let d0: Vec3 = std::array::from_fn(|k| core.position[0][k] - gas.position[0][k]);
            let d1: Vec3 = std::array::from_fn(|k| pm.position[1][k] - p.position[0][k]);
            assert!(d0.iter().zip(&d1).all(|(a, b)| (a - b).abs() < 1e-9));
            assert_eq!(enc.softening, DEFAULT_SOFTENING_SHARE * enc.periastron);
        }
    }

    #[test]
    fn bad_encounters_name_the_key() {
        let gas = blob(10, 1.0);
        let none = PointMasses::new();
        let hole = HoleSpec::new(1.0e3);
        let cases = [
            (hole, 0.0, 5.0, "beta"),
            (hole, f64::NAN, 5.0, "beta"),
            (hole, 1.0, 0.5, "start"),
            (hole, 0.5, 1.5, "start"),
            (HoleSpec::new(-1.0), 1.0, 5.0, "point_mass.mass"),
            (
                HoleSpec {
                    softening: Some(0.0),
                    ..hole
                },
                1.0,
                5.0,
                "point_mass.softening",
            ),
            (
                HoleSpec {
                    accretion_radius: Some(-1.0),
                    ..hole
                },
                1.0,
                5.0,
                "point_mass.accretion_radius",
            ),
        ];
        for (h, beta, start, key) in cases {
            match star_and_hole(&gas, &none, &h, beta, start, 1.0) {
                Err(Error::InvalidParameter { name, .. }) => assert_eq!(name, key),
                other => panic!("{key}: {other:?}"),
            }
        }
        // A hole lighter than the star: r_t < R, so 1 r_t is inside the star.
        assert!(matches!(
            star_and_hole(&gas, &none, &HoleSpec::new(0.01), 1.0, 1.0, 1.0),
            Err(Error::InvalidParameter { name, .. }) if name == "start"
        ));
    }
}
