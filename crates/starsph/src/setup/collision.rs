//! Two stars on a Keplerian two-body orbit: the initial conditions of a collision or a binary.
//!
//! The relative orbit of two point masses M = m₁ + m₂ with periastron r_p and eccentricity e
//! (Murray & Dermott 1999, *Solar System Dynamics*, §2.4–2.5): semi-latus rectum p = r_p (1 + e),
//! r(f) = p / (1 + e cos f), and at true anomaly f the relative velocity has components
//! v_r = √(GM/p) e sin f, v_φ = √(GM/p) (1 + e cos f) (eqs. 2.31–2.32). A parabolic orbit
//! (e = 1, the default of a collision) comes from infinity at rest; a hyperbolic one with speed
//! v_∞ at infinity has e = 1 + r_p v_∞² / (GM) (from the energy ½ v_∞² = GM (e − 1)/(2 r_p)·… i.e.
//! a = −GM/v_∞², r_p = a (1 − e)). The stars start at separation D on the incoming branch (f < 0),
//! each moved rigidly: star 1 to −(m₂/M) r, star 2 to +(m₁/M) r (r the relative position),
//! velocities likewise, so the centre of mass is at rest at the origin. The orbit lies in the x–y
//! plane, periastron on the +x axis.
//!
//! A circular binary: e = 0 and D = r_p = the separation.
//!
//! Dependencies: [`particles`](crate::particles), [`error`](crate::error).

use super::star::StarSpec;
use super::{Demand, SetUp};
use crate::corotating::Frame;
use crate::error::{Error, Result};
use crate::math::norm;
use crate::math::Vec3;
use crate::params::{bad, non_negative, positive_above, EosSection, RunParameters};
use crate::particles::Particles;
use crate::point_mass::PointMasses;
use crate::simulation::{Physics, Relaxation, Simulation};
use serde::Deserialize;
use std::path::Path;

/// The orbit of the two stars.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Orbit {
    /// Periastron separation r_p (> 0).
    pub periastron: f64,
    /// Eccentricity e ≥ 0 (1: parabolic).
    pub eccentricity: f64,
    /// Separation D at the start (r_p ≤ D, and D ≤ apoastron for e < 1).
    pub separation: f64,
    /// G.
    pub gravitational_constant: f64,
}

impl Orbit {
    /// A parabolic (e = 1) or hyperbolic orbit with speed `v_inf` at infinity, for total mass
    /// `mass`: e = 1 + r_p v_∞² / (G M).
    pub fn from_speed_at_infinity(
        periastron: f64,
        v_inf: f64,
        separation: f64,
        mass: f64,
        g: f64,
    ) -> Orbit {
        Orbit {
            periastron,
            eccentricity: 1.0 + periastron * v_inf * v_inf / (g * mass),
            separation,
            gravitational_constant: g,
        }
    }

    /// A circular orbit at `separation`.
    pub fn circular(separation: f64, g: f64) -> Orbit {
        Orbit {
            periastron: separation,
            eccentricity: 0.0,
            separation,
            gravitational_constant: g,
        }
    }

    /// The relative position and velocity (star 2 − star 1) at the start, for total mass `mass`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `periastron`, `eccentricity` or `separation` when they are
    /// out of range (D < r_p, or D beyond the apoastron of an ellipse).
    pub fn relative_state(&self, mass: f64) -> Result<PhaseState> {
        let bad = |name: &str, message: String| Error::InvalidParameter {
            name: name.into(),
            message,
        };
        let (rp, e, d) = (self.periastron, self.eccentricity, self.separation);
        if !(rp.is_finite() && rp > 0.0) {
            return Err(bad(
                "periastron",
                format!("must be a finite number > 0, got {rp}"),
            ));
        }
        if !(e.is_finite() && e >= 0.0) {
            return Err(bad(
                "eccentricity",
                format!("must be a finite number ≥ 0, got {e}"),
            ));
        }
        if !(d.is_finite() && d >= rp * (1.0 - 1e-12)) {
            return Err(bad(
                "separation",
                format!("the start separation {d} must be at least the periastron {rp}"),
            ));
        }
        if e < 1.0 {
            let apo = rp * (1.0 + e) / (1.0 - e);
            if d > apo * (1.0 + 1e-12) {
                return Err(bad("separation", format!("the start separation {d} is beyond the apoastron {apo} of an orbit with e = {e}")));
            }
        }
        let positive = |x: f64| x.is_finite() && x > 0.0;
        if !positive(mass) || !positive(self.gravitational_constant) {
            return Err(bad(
                "mass",
                format!(
                    "the total mass {mass} and G {} must be finite and > 0",
                    self.gravitational_constant
                ),
            ));
        }
        let p = rp * (1.0 + e);
        // True anomaly at r = D on the incoming branch: cos f = (p/D − 1)/e (Murray & Dermott eq.
        // 2.20); f = 0 at periastron (and for a circle).
        let f = if e > 0.0 {
            -((p / d - 1.0) / e).clamp(-1.0, 1.0).acos()
        } else {
            0.0
        };
        let (s, c) = f.sin_cos();
        let r = p / (1.0 + e * c);
        let k = (self.gravitational_constant * mass / p).sqrt();
        let (v_r, v_phi) = (k * e * s, k * (1.0 + e * c));
        Ok(PhaseState {
            position: [r * c, r * s, 0.0],
            velocity: [v_r * c - v_phi * s, v_r * s + v_phi * c, 0.0],
        })
    }
}

/// A position and a velocity (of a body, a centre of mass, or star 2 relative to star 1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PhaseState {
    /// Position.
    pub position: Vec3,
    /// Velocity.
    pub velocity: Vec3,
}

/// The mass of a star, its centre of mass and its mean (mass-weighted) velocity.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CentreOfMass {
    /// Total mass.
    pub mass: f64,
    /// Centre of mass.
    pub position: Vec3,
    /// Mass-weighted mean velocity.
    pub velocity: Vec3,
}

/// Mass, centre of mass and mean (mass-weighted) velocity of a star.
pub fn centre_of_mass(p: &Particles) -> CentreOfMass {
    let mut m = 0.0;
    let mut x = [0.0; 3];
    let mut v = [0.0; 3];
    for i in 0..p.len() {
        m += p.mass[i];
        for k in 0..3 {
            x[k] += p.mass[i] * p.position[i][k];
            v[k] += p.mass[i] * p.velocity[i][k];
        }
    }
    CentreOfMass {
        mass: m,
        position: x.map(|c| c / m),
        velocity: v.map(|c| c / m),
    }
}

/// Largest distance of a particle of `p` from `centre` (the star's radius about its centre of mass,
/// with `centre` from [`centre_of_mass`]).
pub fn extent(p: &Particles, c: &Vec3) -> f64 {
    p.position
        .iter()
        .map(|x| ((x[0] - c[0]).powi(2) + (x[1] - c[1]).powi(2) + (x[2] - c[2]).powi(2)).sqrt())
        .fold(0.0, f64::max)
}

/// The two stars on `orbit` in the centre-of-mass frame (module doc): each is moved rigidly (its
/// own centre of mass and mean velocity removed first), star 1's particles first, their `star`
/// field set to 1 and 2.
///
/// # Errors
/// Those of [`Orbit::relative_state`]; [`Error::InvalidParameter`] naming `separation` when the
/// stars would overlap at the start (D ≤ R₁ + R₂, the radii of their outermost particles) and
/// `star1`/`star2` when one has no particles or no mass.
pub fn two_stars(star1: &Particles, star2: &Particles, orbit: &Orbit) -> Result<Particles> {
    let none = PointMasses::new();
    Ok(two_stars_with_points((star1, &none), (star2, &none), orbit)?.0)
}

/// [`two_stars`] for stars that carry point masses (a softened core): each star's gas and point
/// masses are moved together, rigidly, about the centre of mass of both; the point masses of
/// star 1 come first, and their `star` tags are set to 1 and 2 as the gas's are. The radius that
/// the overlap check uses is the gas's, about that centre.
///
/// # Errors
/// Those of [`two_stars`].
pub fn two_stars_with_points(
    star1: (&Particles, &PointMasses),
    star2: (&Particles, &PointMasses),
    orbit: &Orbit,
) -> Result<(Particles, PointMasses)> {
    for (name, (s, pm)) in [("star1", star1), ("star2", star2)] {
        if s.is_empty() || !(s.mass.iter().sum::<f64>() > 0.0) {
            return Err(Error::InvalidParameter {
                name: name.into(),
                message: "a star needs particles of positive mass".into(),
            });
        }
        s.check_lengths()?;
        pm.check_lengths()?;
    }
    let (c1, c2) = (
        star_centre_of_mass(star1.0, star1.1),
        star_centre_of_mass(star2.0, star2.1),
    );
    let (m1, x1, v1) = (c1.mass, c1.position, c1.velocity);
    let (m2, x2, v2) = (c2.mass, c2.position, c2.velocity);
    let (r1, r2) = (extent(star1.0, &x1), extent(star2.0, &x2));
    if orbit.separation <= r1 + r2 {
        return Err(Error::InvalidParameter {
            name: "separation".into(),
            message: format!("the stars (radii {r1:.6} and {r2:.6}) overlap at the start separation {}; start them at least {:.6} apart", orbit.separation, r1 + r2),
        });
    }
    let total = m1 + m2;
    let rel = orbit.relative_state(total)?;
    let (rel_x, rel_v) = (rel.position, rel.velocity);
    let shift = |c: &Vec3, w: &Vec3, sign: f64, share: f64| -> (Vec3, Vec3) {
        (
            std::array::from_fn(|k| sign * share * rel_x[k] - c[k]),
            std::array::from_fn(|k| sign * share * rel_v[k] - w[k]),
        )
    };
    let place = |(s, pm): (&Particles, &PointMasses), (dx, dv): (Vec3, Vec3), id: i32| {
        let mut out = s.clone();
        for i in 0..out.len() {
            for k in 0..3 {
                out.position[i][k] += dx[k];
                out.velocity[i][k] += dv[k];
            }
        }
        out.star.fill(id);
        let mut points = pm.clone();
        for i in 0..points.len() {
            for k in 0..3 {
                points.position[i][k] += dx[k];
                points.velocity[i][k] += dv[k];
            }
        }
        points.star.fill(id);
        (out, points)
    };
    let (mut p, mut pm) = place(star1, shift(&x1, &v1, -1.0, m2 / total), 1);
    let (p2, pm2) = place(star2, shift(&x2, &v2, 1.0, m1 / total), 2);
    p.append(p2);
    pm.append(pm2);
    Ok((p, pm))
}

/// The centre of mass of a star's gas `p` and its point masses `pm` ([`centre_of_mass`] of the
/// gas alone when there are none).
pub fn star_centre_of_mass(p: &Particles, pm: &PointMasses) -> CentreOfMass {
    let gas = centre_of_mass(p);
    if pm.is_empty() {
        return gas;
    }
    let mut m = gas.mass;
    let mut x = gas.position.map(|c| c * gas.mass);
    let mut v = gas.velocity.map(|c| c * gas.mass);
    for i in 0..pm.len() {
        m += pm.mass[i];
        for k in 0..3 {
            x[k] += pm.mass[i] * pm.position[i][k];
            v[k] += pm.mass[i] * pm.velocity[i][k];
        }
    }
    CentreOfMass {
        mass: m,
        position: x.map(|c| c / m),
        velocity: v.map(|c| c / m),
    }
}

/// Which orbit two stars are put on: the one choice among `circular`, `eccentricity` and `vinf`
/// (parabolic when none is given), shared by `[initial] kind = "collision"` and
/// `starsph setup collision`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum OrbitChoice {
    /// A circular binary at the start separation (e = 0, r_p = D).
    Circular,
    /// A conic of eccentricity e and periastron r_p.
    Eccentricity(f64),
    /// A parabolic (v∞ = 0) or hyperbolic orbit with speed v∞ at infinity and periastron r_p,
    /// e = 1 + r_p v∞² / (GM).
    VInfinity(f64),
}

impl OrbitChoice {
    /// The choice that the keys (or command-line options) name: `circular`, else `eccentricity`,
    /// else `vinf` (0, parabolic, when absent). Checking that at most one is given is the
    /// caller's (the error names its own keys).
    pub fn from_keys(circular: bool, eccentricity: Option<f64>, vinf: Option<f64>) -> OrbitChoice {
        if circular {
            OrbitChoice::Circular
        } else {
            match (eccentricity, vinf) {
                (Some(e), _) => OrbitChoice::Eccentricity(e),
                (None, v) => OrbitChoice::VInfinity(v.unwrap_or(0.0)),
            }
        }
    }

    /// The orbit of two stars of total mass `mass` starting `separation` apart, with periastron
    /// `periastron` (unused when circular) and gravitational constant `g`.
    pub fn orbit(self, periastron: f64, separation: f64, mass: f64, g: f64) -> Orbit {
        match self {
            OrbitChoice::Circular => Orbit::circular(separation, g),
            OrbitChoice::Eccentricity(e) => Orbit {
                periastron,
                eccentricity: e,
                separation,
                gravitational_constant: g,
            },
            OrbitChoice::VInfinity(v) => {
                Orbit::from_speed_at_infinity(periastron, v, separation, mass, g)
            }
        }
    }
}

/// `kind = "collision"`: two stars on a Keplerian orbit, each relaxed first for `relax_time`
/// dynamical times t_dyn = √(R³/GM) with StarSmasher's drag (`damping_time` in units of t_dyn);
/// open boundaries, ideal gas, `[gravity]` needed. Parabolic unless `vinf` (hyperbolic) or
/// `eccentricity` is given; `circular = true` puts them on a circular orbit of radius
/// `separation`. A star with a softened core (`core_mass` or `core_radius`) relaxes with its core
/// (the core is a body of the relaxation, under the same drag), and the cores, moved with their
/// stars, are the run's point masses
/// ([`SetUp::build_with_point_masses`]).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CollisionSetup {
    /// The first star (and the second, unless `star2` is given).
    pub star: StarSpec,
    /// The second star.
    #[serde(default)]
    pub star2: Option<StarSpec>,
    /// Dynamical times of relaxation for each star before they are placed (0: none).
    #[serde(default)]
    pub relax_time: f64,
    /// Drag time of the relaxation, in t_dyn.
    #[serde(default = "one")]
    pub damping_time: f64,
    /// Periastron separation r_p (ignored when circular).
    #[serde(default)]
    pub periastron: f64,
    /// Separation D at the start.
    pub separation: f64,
    /// Speed at infinity (hyperbolic orbit).
    #[serde(default)]
    pub vinf: Option<f64>,
    /// Eccentricity.
    #[serde(default)]
    pub eccentricity: Option<f64>,
    /// A circular binary.
    #[serde(default)]
    pub circular: bool,
}

fn one() -> f64 {
    1.0
}

impl CollisionSetup {
    /// The orbit the keys choose.
    pub fn orbit_choice(&self) -> OrbitChoice {
        OrbitChoice::from_keys(self.circular, self.eccentricity, self.vinf)
    }
}

impl SetUp for CollisionSetup {
    fn validate(&self, run: &RunParameters) -> Result<()> {
        self.star.validate("initial.star")?;
        if let Some(s2) = &self.star2 {
            s2.validate("initial.star2")?;
            if s2.gamma != self.star.gamma {
                return Err(bad(
                    "initial.star2.gamma",
                    "both stars need the same gamma (one EOS)".into(),
                ));
            }
        }
        if !matches!(run.eos, EosSection::Ideal { gamma } if gamma == self.star.gamma) {
            return Err(bad(
                "eos.gamma",
                format!(
                    "a collision needs kind = \"ideal\" with the stars' gamma = {}",
                    self.star.gamma
                ),
            ));
        }
        if run.gravity.is_none() {
            return Err(bad(
                "gravity",
                "a collision needs self-gravity: add a [gravity] section".into(),
            ));
        }
        non_negative("initial.relax_time", self.relax_time)?;
        for (key, spec) in [
            ("initial.star", Some(&self.star)),
            ("initial.star2", self.star2.as_ref()),
        ] {
            if spec.is_some_and(|s| s.omega_spin != 0.0) && self.relax_time <= 0.0 {
                return Err(bad(
                    &format!("{key}.omega_spin"),
                    "a spinning star is relaxed to its rotation: give relax_time > 0".into(),
                ));
            }
        }
        positive_above("initial.damping_time", self.damping_time, 0.0)?;
        positive_above("initial.separation", self.separation, 0.0)?;
        if self.vinf.is_some() && self.eccentricity.is_some() {
            return Err(bad(
                "initial.vinf",
                "give vinf or eccentricity, not both".into(),
            ));
        }
        if self.circular {
            if self.vinf.is_some() || self.eccentricity.is_some() {
                return Err(bad(
                    "initial.circular",
                    "a circular orbit takes neither vinf nor eccentricity".into(),
                ));
            }
        } else {
            positive_above("initial.periastron", self.periastron, 0.0)?;
            if let Some(v) = self.vinf {
                non_negative("initial.vinf", v)?;
            }
        }
        Ok(())
    }

    fn demand(&self, _run: &RunParameters) -> Option<Demand> {
        // Both stars are held at once; the larger one's key is named.
        let first = self.star.particles as f64;
        Some(match &self.star2 {
            Some(s2) if s2.particles > self.star.particles => Demand::new(
                "initial.star2.particles",
                s2.particles,
                first + s2.particles as f64,
            ),
            Some(s2) => Demand::new(
                "initial.star.particles",
                self.star.particles,
                first + s2.particles as f64,
            ),
            None => Demand::new("initial.star.particles", self.star.particles, 2.0 * first),
        })
    }

    /// The gas alone; a star with a softened core is refused (naming its `core_mass` or
    /// `core_radius`): its point mass needs
    /// [`build_with_point_masses`](SetUp::build_with_point_masses).
    fn build(&self, run: &RunParameters, base: &Path) -> Result<Particles> {
        for (spec, prefix) in [
            (Some(&self.star), "initial.star"),
            (self.star2.as_ref(), "initial.star2"),
        ] {
            if let Some(key) = spec.and_then(|s| s.core_key(prefix)) {
                return Err(Error::InvalidParameter {
                    name: key,
                    message: "this star has a point-mass core, which only a set-up that carries point masses can use".into(),
                });
            }
        }
        Ok(self.build_with_point_masses(run, base)?.0)
    }

    fn build_with_point_masses(
        &self,
        run: &RunParameters,
        base: &Path,
    ) -> Result<(Particles, PointMasses)> {
        let relaxed = |spec: &StarSpec, prefix: &str| {
            relaxed_star(run, spec, base, prefix, self.relax_time, self.damping_time)
        };
        let first = relaxed(&self.star, "initial.star")?;
        let second = match &self.star2 {
            Some(s2) => relaxed(s2, "initial.star2")?,
            None => first.clone(),
        };
        let total = star_centre_of_mass(&first.0, &first.1).mass
            + star_centre_of_mass(&second.0, &second.1).mass;
        let orbit = self.orbit_choice().orbit(
            self.periastron,
            self.separation,
            total,
            run.gravitational_constant(),
        );
        two_stars_with_points((&first.0, &first.1), (&second.0, &second.1), &orbit).map_err(|e| {
            match e {
                Error::InvalidParameter { name, message } if !name.contains('.') => {
                    Error::InvalidParameter {
                        name: format!("initial.{name}"),
                        message,
                    }
                }
                e => e,
            }
        })
    }
}

/// A star of `spec` relaxed for `relax_time` dynamical times √(R³/GM) by the drag of
/// [`Simulation`] with t_relax = `damping_time` t_dyn and the physics of `run`, then put at rest
/// (Rasio & Shapiro 1992, §2.3; StarSmasher's nrelax = 1): its gas particles and its point masses
/// (none, or the softened core). Keys are named `prefix.key`. With `omega_spin` Ω ≠ 0 it relaxes
/// in the frame rotating at Ω (the centrifugal term about its centre of mass, [`Frame::Spin`])
/// and then turns rigidly, v = Ω ẑ × (r − r_cm).
///
/// A softened core relaxes with the gas: the point mass is a body of the relaxation
/// ([`Simulation::with_point_masses`]), it feels the gas's gravity and the same drag, and it is not
/// held in place. The drag −v/t_relax acts on every mass, so the total momentum, zero at the
/// start, stays zero and the centre of mass of gas + core stays at the origin; the core, at the
/// bottom of the gas's potential well, is a damped oscillator about it. (Holding the core fixed
/// would put an external force on the star.) M in t_dyn is gas + core.
pub(crate) fn relaxed_star(
    run: &RunParameters,
    spec: &StarSpec,
    base: &Path,
    prefix: &str,
    relax_time: f64,
    damping_time: f64,
) -> Result<(Particles, PointMasses)> {
    let (p, cores) = spec.star_on_entropy(base, prefix, run.sph.neighbours)?;
    if relax_time <= 0.0 {
        return Ok((p, cores));
    }
    let t_dyn = star_dynamical_time(&p, &cores, run.gravitational_constant());
    let frame = if spec.omega_spin != 0.0 {
        Frame::Spin {
            omega: spec.omega_spin,
        }
    } else {
        Frame::Inertial
    };
    let mut physics = Physics::from_params(run)?;
    physics.relaxation = Some(Relaxation {
        damping_time: damping_time * t_dyn,
        gamma: spec.gamma,
        frame,
    });
    let mut sim = Simulation::with_point_masses(physics, p, cores)?;
    relax_until(
        &mut sim,
        relax_time * t_dyn,
        run.run.max_steps,
        prefix,
        |_| {},
    )?;
    let mut p = sim.particles;
    let mut cores = sim.point_masses;
    p.velocity.fill([0.0; 3]);
    cores.velocity.fill([0.0; 3]);
    if spec.omega_spin != 0.0 {
        let c = crate::corotating::centre_of_mass(&p);
        crate::corotating::set_rigid_rotation(&mut p, spec.omega_spin, c);
        for (x, v) in cores.position.iter().zip(cores.velocity.iter_mut()) {
            *v = [
                -spec.omega_spin * (x[1] - c[1]),
                spec.omega_spin * (x[0] - c[0]),
                0.0,
            ];
        }
    }
    Ok((p, cores))
}

/// t_dyn = √(R³/GM) of a star about the origin (R its outermost particle's distance, M its mass).
pub(crate) fn dynamical_time(p: &Particles, g: f64) -> f64 {
    star_dynamical_time(p, &PointMasses::new(), g)
}

/// [`dynamical_time`] of a star with point masses: M is the gas's mass and theirs, R the gas's.
pub(crate) fn star_dynamical_time(p: &Particles, pm: &PointMasses, g: f64) -> f64 {
    let mass: f64 = p.mass.iter().sum::<f64>() + pm.mass.iter().sum::<f64>();
    let radius = p.position.iter().map(norm).fold(0.0, f64::max);
    (radius.powi(3) / (g * mass)).sqrt()
}

/// Advances `sim` to time `end` at the steps its rates allow (the last one clipped onto `end`),
/// calling `after_step` after each.
///
/// # Errors
/// Those of [`Simulation::advance`]; [`Error::InvalidParameter`] naming `run.max_steps` when
/// `max_steps` steps do not reach `end` (`what` names the relaxation in the message).
pub(crate) fn relax_until(
    sim: &mut Simulation,
    end: f64,
    max_steps: u64,
    what: &str,
    mut after_step: impl FnMut(&mut Simulation),
) -> Result<()> {
    while sim.time < end * (1.0 - 1e-12) {
        if sim.step >= max_steps {
            return Err(Error::InvalidParameter {
                name: "run.max_steps".into(),
                message: format!(
                    "relaxation of {what}: {} steps and t = {} < {end}",
                    sim.step, sim.time
                ),
            });
        }
        let dt = sim.allowed_dt().min(end - sim.time);
        sim.advance(dt)?;
        after_step(sim);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The keys choose one orbit: circular over eccentricity over v∞ (0: parabolic), each the
    /// orbit of its own constructor.
    #[test]
    fn orbit_choice_from_keys() {
        let (rp, d, m, g) = (0.25, 3.0, 2.0, 1.5);
        let cases = [
            ((true, None, None), Orbit::circular(d, g)),
            (
                (false, Some(0.5), None),
                Orbit {
                    periastron: rp,
                    eccentricity: 0.5,
                    separation: d,
                    gravitational_constant: g,
                },
            ),
            (
                (false, None, Some(0.4)),
                Orbit::from_speed_at_infinity(rp, 0.4, d, m, g),
            ),
            (
                (false, None, None),
                Orbit::from_speed_at_infinity(rp, 0.0, d, m, g),
            ),
        ];
        for ((circular, e, v), want) in cases {
            let got = OrbitChoice::from_keys(circular, e, v).orbit(rp, d, m, g);
            assert_eq!(got, want, "{circular} {e:?} {v:?}");
        }
        // Parabolic: e = 1 exactly; hyperbolic e = 1 + r_p v∞²/(GM).
        assert_eq!(
            OrbitChoice::VInfinity(0.0).orbit(rp, d, m, g).eccentricity,
            1.0
        );
        let e = OrbitChoice::VInfinity(0.4).orbit(rp, d, m, g).eccentricity;
        assert!((e - (1.0 + rp * 0.16 / (g * m))).abs() < 1e-15);
    }

    fn energy_and_momentum(x: Vec3, v: Vec3, gm: f64) -> (f64, f64) {
        let r = (x[0] * x[0] + x[1] * x[1]).sqrt();
        (
            0.5 * (v[0] * v[0] + v[1] * v[1]) - gm / r,
            x[0] * v[1] - x[1] * v[0],
        )
    }

    #[test]
    fn orbits_have_their_energy_and_angular_momentum() {
        let (gm, rp) = (2.0, 0.3);
        for (e, d) in [(1.0, 5.0), (1.7, 4.0), (0.5, 0.6), (0.0, 0.3)] {
            let o = Orbit {
                periastron: rp,
                eccentricity: e,
                separation: d,
                gravitational_constant: 1.0,
            };
            let PhaseState {
                position: x,
                velocity: v,
            } = o.relative_state(gm).unwrap();
            let (energy, l) = energy_and_momentum(x, v, gm);
            // E = GM (e − 1) / (2 r_p), L = √(GM r_p (1 + e)) (Murray & Dermott eqs. 2.26–2.27).
            assert!(
                (energy - gm * (e - 1.0) / (2.0 * rp)).abs() < 1e-12,
                "e = {e}: E = {energy}"
            );
            assert!(
                (l - (gm * rp * (1.0 + e)).sqrt()).abs() < 1e-12,
                "e = {e}: L = {l}"
            );
            assert!(((x[0] * x[0] + x[1] * x[1]).sqrt() - d).abs() < 1e-12);
            if e > 0.0 {
                assert!(x[0] * v[0] + x[1] * v[1] < 0.0, "approaching");
            }
        }
        let o = Orbit::from_speed_at_infinity(rp, 0.5, 10.0, gm, 1.0);
        let PhaseState {
            position: x,
            velocity: v,
        } = o.relative_state(gm).unwrap();
        assert!(
            (energy_and_momentum(x, v, gm).0 - 0.125).abs() < 1e-12,
            "½ v∞²"
        );
    }

    #[test]
    fn bad_orbits_name_the_parameter() {
        let cases = [
            (0.0, 1.0, 1.0, "periastron"),
            (0.3, -1.0, 1.0, "eccentricity"),
            (0.3, 1.0, 0.2, "separation"),
            (0.3, 0.5, 1.0, "separation"),
        ];
        for (rp, e, d, key) in cases {
            let o = Orbit {
                periastron: rp,
                eccentricity: e,
                separation: d,
                gravitational_constant: 1.0,
            };
            match o.relative_state(1.0) {
                Err(Error::InvalidParameter { name, .. }) => assert_eq!(name, key),
                other => panic!("{other:?}"),
            }
        }
    }

    fn blob(n: usize, m: f64) -> Particles {
        let mut p = Particles::zeroed(n);
        for i in 0..n {
            let t = i as f64 / n as f64 * std::f64::consts::TAU;
            p.position[i] = [0.5 * t.cos() + 3.0, 0.5 * t.sin(), 0.1 * (i % 3) as f64];
            p.velocity[i] = [1.0, 0.0, 0.0];
            p.mass[i] = m / n as f64;
        }
        p
    }

    #[test]
    fn two_stars_in_the_centre_of_mass_frame() {
        let (s1, s2) = (blob(30, 1.0), blob(20, 0.5));
        let o = Orbit {
            periastron: 0.25,
            eccentricity: 1.0,
            separation: 4.0,
            gravitational_constant: 1.0,
        };
        let p = two_stars(&s1, &s2, &o).unwrap();
        assert_eq!(p.len(), 50);
        let CentreOfMass {
            mass: m,
            position: x,
            velocity: v,
        } = centre_of_mass(&p);
        assert!((m - 1.5).abs() < 1e-12);
        assert!(x.iter().chain(&v).all(|c| c.abs() < 1e-12), "{x:?} {v:?}");
        let CentreOfMass {
            position: c1,
            velocity: w1,
            ..
        } = centre_of_mass(&Particles {
            position: p.position[..30].to_vec(),
            velocity: p.velocity[..30].to_vec(),
            mass: p.mass[..30].to_vec(),
            ..Particles::zeroed(0)
        });
        let CentreOfMass {
            position: c2,
            velocity: w2,
            ..
        } = centre_of_mass(&Particles {
            position: p.position[30..].to_vec(),
            velocity: p.velocity[30..].to_vec(),
            mass: p.mass[30..].to_vec(),
            ..Particles::zeroed(0)
        });
        let PhaseState {
            position: rx,
            velocity: rv,
        } = o.relative_state(1.5).unwrap();
        for k in 0..3 {
            assert!((c2[k] - c1[k] - rx[k]).abs() < 1e-12 && (w2[k] - w1[k] - rv[k]).abs() < 1e-12);
        }
        assert!(p.star[..30].iter().all(|&s| s == 1) && p.star[30..].iter().all(|&s| s == 2));
        let touching = Orbit {
            separation: 0.9,
            ..o
        };
        assert!(
            matches!(two_stars(&s1, &s2, &touching), Err(Error::InvalidParameter { name, .. }) if name == "separation")
        );
    }
}
