//! A binary in corotation: two stars relaxed in the frame that rotates with their circular
//! orbit, then set turning in the inertial frame.
//!
//! The steps of `[initial] kind = "binary"` (Rasio & Shapiro 1994, ApJ 432, 242, §2;
//! StarSmasher's nrelax = 2, Lombardi et al. 2011):
//! 1. each star is built and relaxed alone for `relax_time` dynamical times, as in a collision;
//! 2. they are placed `separation` a apart on the x axis about their centre of mass (star 1 at
//!    x₁ = −(M₂/M) a, star 2 at x₂ = +(M₁/M) a, both at rest; the `star` tags 1 and 2);
//! 3. they relax together for `corotating_time` orbital periods P = 2π √(a³/(G M)) in the frame
//!    rotating about z at Ω, with the drag −v/t_relax and the centrifugal term Ω² (x, y, 0)
//!    ([`crate::corotating`]); Ω² is recomputed at every rate evaluation from the net force of
//!    gravity and pressure on each star's centre of mass, and after every step each star is
//!    moved rigidly so that its centre of mass is back at (x_s, 0, 0) and its mean velocity is
//!    removed (StarSmasher's `cmadj`): the separation and the axis stay fixed, the shapes relax
//!    to the tidal and rotational distortion of corotation;
//! 4. the velocities of the rotating frame are dropped and every particle gets the rigid
//!    rotation v = Ω ẑ × r of the last Ω: a circular orbit with both stars synchronised, centre
//!    of mass at the origin and at rest.
//!
//! The mass ratio is the stars' own. Overlapping stars (a ≤ R₁ + R₂, the outermost particles)
//! are refused as in a collision; stars that overflow their Roche lobes (a contact binary) are
//! not.
//!
//! Dependencies: [`particles`](crate::particles), [`error`](crate::error),
//! [`corotating`](crate::corotating), [`simulation`](crate::simulation) (the relaxations).

use super::collision::{dynamical_time, relax_until, relaxed_star, two_stars, Orbit};
use super::star::StarSpec;
use super::{Demand, SetUp};
use crate::corotating::{centre_of_mass, hold_centres, set_rigid_rotation, star_centres, Frame};
use crate::error::{Error, Result};
use crate::params::{bad, non_negative, positive_above, EosSection, RunParameters};
use crate::particles::Particles;
use crate::simulation::{Physics, Relaxation, Simulation};
use serde::Deserialize;
use std::path::Path;

/// `kind = "binary"`: two stars relaxed alone for `relax_time` t_dyn (as a collision's), placed
/// `separation` apart, relaxed in corotation for `corotating_time` orbital periods, then
/// turning at the Ω of corotation (module docs). Ideal gas, `[gravity]` needed.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct BinarySetup {
    /// The first star (and the second, unless `star2` is given).
    pub star: StarSpec,
    /// The second star.
    #[serde(default)]
    pub star2: Option<StarSpec>,
    /// Dynamical times √(R³/GM) of relaxation for each star alone before they are placed (0:
    /// none).
    #[serde(default)]
    pub relax_time: f64,
    /// Drag time of both relaxations, in t_dyn (of the star with the longer t_dyn for the
    /// corotating one).
    #[serde(default = "one")]
    pub damping_time: f64,
    /// Separation a of the centres of mass.
    pub separation: f64,
    /// Orbital periods P = 2π √(a³/(G M)) of relaxation in the corotating frame (0: none; Ω is
    /// then that of the forces at the placement).
    #[serde(default)]
    pub corotating_time: f64,
}

fn one() -> f64 {
    1.0
}

/// The outcome of a corotating relaxation ([`corotating_binary`]).
#[derive(Clone, Debug, PartialEq)]
pub struct CorotatingBinary {
    /// The particles in the inertial frame, v = Ω ẑ × r.
    pub particles: Particles,
    /// The Ω they turn at (that of the last rate evaluation).
    pub omega: f64,
    /// (t, Ω²) at the start and after every step of the relaxation.
    pub history: Vec<(f64, f64)>,
}

/// The options of [`corotating_binary`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CorotatingOptions {
    /// The drag time t_relax (code units).
    pub damping_time: f64,
    /// The γ of the entropy each particle is held on.
    pub gamma: f64,
    /// The time of the relaxation (code units; 0: none).
    pub time: f64,
    /// The most steps it may take.
    pub max_steps: u64,
}

/// Relaxes two placed stars (particles tagged 1 and 2 on the x axis about their centre of mass,
/// e.g. from [`two_stars`]) in the corotating frame with the physics `physics` (its relaxation
/// replaced), holding each star's centre of mass at its place, and sets them turning at the
/// final Ω (module docs, steps 3–4).
///
/// # Errors
/// Those of [`Simulation`]; [`Error::InvalidParameter`] naming `separation` when the forces do
/// not hold the stars in a corotating frame ([`crate::corotating::omega_squared`]) and
/// `run.max_steps` when `max_steps` steps do not reach the end.
pub fn corotating_binary(
    physics: Physics,
    mut stars: Particles,
    options: &CorotatingOptions,
) -> Result<CorotatingBinary> {
    stars.velocity.fill([0.0; 3]);
    let zero = vec![[0.0; 3]; stars.len()];
    let targets: Vec<(i32, f64)> = star_centres(&stars.star, &stars.mass, &stars.position, &zero)
        .iter()
        .map(|c| (c.star, c.position[0]))
        .collect();
    hold_centres(&mut stars, &targets);
    let mut physics = physics;
    physics.relaxation = Some(Relaxation {
        damping_time: options.damping_time,
        gamma: options.gamma,
        frame: Frame::Corotating { omega_squared: 0.0 },
    });
    let omega_squared = |sim: &Simulation| match sim.physics.relaxation {
        Some(Relaxation {
            frame: Frame::Corotating { omega_squared },
            ..
        }) => omega_squared,
        _ => 0.0,
    };
    let mut sim = Simulation::new(physics, stars)?;
    let mut history = vec![(sim.time, omega_squared(&sim))];
    relax_until(
        &mut sim,
        options.time,
        options.max_steps,
        "the binary in corotation",
        |sim| {
            hold_centres(&mut sim.particles, &targets);
            history.push((sim.time, omega_squared(sim)));
        },
    )?;
    let omega = omega_squared(&sim).sqrt();
    let mut particles = sim.particles;
    let c = centre_of_mass(&particles);
    set_rigid_rotation(&mut particles, omega, c);
    Ok(CorotatingBinary {
        particles,
        omega,
        history,
    })
}

/// `initial.` before a key that names no section (the keys of the library's functions).
fn in_initial(e: Error) -> Error {
    match e {
        Error::InvalidParameter { name, message } if !name.contains('.') => {
            Error::InvalidParameter {
                name: format!("initial.{name}"),
                message,
            }
        }
        e => e,
    }
}

impl BinarySetup {
    /// The binary of these keys, with the record of its corotating relaxation.
    ///
    /// # Errors
    /// Those of the stars' relaxations, of [`two_stars`] (`initial.separation` when the stars
    /// overlap) and of [`corotating_binary`].
    pub fn build_binary(&self, run: &RunParameters, base: &Path) -> Result<CorotatingBinary> {
        let relaxed = |spec: &StarSpec, prefix: &str| {
            Ok::<_, Error>(
                relaxed_star(run, spec, base, prefix, self.relax_time, self.damping_time)?.0,
            )
        };
        let first = relaxed(&self.star, "initial.star")?;
        let second = match &self.star2 {
            Some(s2) => relaxed(s2, "initial.star2")?,
            None => first.clone(),
        };
        let g = run.gravitational_constant();
        let placed =
            two_stars(&first, &second, &Orbit::circular(self.separation, g)).map_err(in_initial)?;
        let mass: f64 = placed.mass.iter().sum();
        let period = std::f64::consts::TAU * (self.separation.powi(3) / (g * mass)).sqrt();
        let t_dyn = dynamical_time(&first, g).max(dynamical_time(&second, g));
        let options = CorotatingOptions {
            damping_time: self.damping_time * t_dyn,
            gamma: self.star.gamma,
            time: self.corotating_time * period,
            max_steps: run.run.max_steps,
        };
        corotating_binary(Physics::from_params(run)?, placed, &options).map_err(in_initial)
    }
}

impl SetUp for BinarySetup {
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
        for (key, spec) in [
            ("initial.star", Some(&self.star)),
            ("initial.star2", self.star2.as_ref()),
        ] {
            if spec.is_some_and(|s| s.omega_spin != 0.0) {
                return Err(bad(
                    &format!("{key}.omega_spin"),
                    "a binary's stars corotate with the orbit: omega_spin is not taken".into(),
                ));
            }
            if let Some(core) = spec.and_then(|s| s.core_key(key)) {
                return Err(bad(
                    &core,
                    "a binary's corotating relaxation does not carry point masses: a star with a softened core can be a collision's (kind = \"collision\") but not a binary's".into(),
                ));
            }
        }
        if !matches!(run.eos, EosSection::Ideal { gamma } if gamma == self.star.gamma) {
            return Err(bad(
                "eos.gamma",
                format!(
                    "a binary needs kind = \"ideal\" with the stars' gamma = {}",
                    self.star.gamma
                ),
            ));
        }
        if run.gravity.is_none() {
            return Err(bad(
                "gravity",
                "a binary needs self-gravity: add a [gravity] section".into(),
            ));
        }
        non_negative("initial.relax_time", self.relax_time)?;
        positive_above("initial.damping_time", self.damping_time, 0.0)?;
        positive_above("initial.separation", self.separation, 0.0)?;
        non_negative("initial.corotating_time", self.corotating_time)?;
        Ok(())
    }

    fn demand(&self, _run: &RunParameters) -> Option<Demand> {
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

    fn build(&self, run: &RunParameters, base: &Path) -> Result<Particles> {
        Ok(self.build_binary(run, base)?.particles)
    }
}
