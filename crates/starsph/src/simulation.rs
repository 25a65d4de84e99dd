//! The run: kick-drift-kick leapfrog of the SPH equations, with outputs and diagnostics.
//!
//! One step (ARCHITECTURE.md; StarSmasher's order), from t to t + Δt:
//! 1. kick: v ← v + a Δt/2, u ← u + (du/dt) Δt/2;
//! 2. drift: x ← x + v Δt (wrapped into the box on periodic axes);
//! 3. rates at t + Δt ([`Simulation::compute_rates`]): smoothing lengths (exact N_N, or the StarCrash
//!    update), density, pressure and sound speed, ∇·v and |∇×v|, Balsara factors, hydro
//!    accelerations and du/dt — evaluated with the velocities and energies predicted to t + Δt,
//!    ṽ = v + a_old Δt/2, ũ = u + (du/dt)_old Δt/2 (Springel 2005, MNRAS 364, 1105, §3);
//! 4. kick: v ← v + a Δt/2, u ← u + (du/dt) Δt/2;
//! 5. the next Δt = min_i [C h_i / v_sig,i, C_a √(h_i / |a_i|)] (Monaghan 1992, §10.3; Courant
//!    factor C, acceleration factor C_a), clipped so that outputs and the end fall on a step;
//! 6. diagnostics (energies, momentum, angular momentum) and outputs on schedule.
//!
//! Self-gravity (`[gravity]`, [`crate::gravity`]): after the hydro pass of step 3 the softened
//! gravitational accelerations and potentials of the current positions are added (ARCHITECTURE.md step
//! 4); E_pot = ½ Σ m_i φ_i enters the energy. Relaxation (`[relaxation]`, StarSmasher's
//! nrelax = 1; Rasio & Shapiro 1992, §2.3): a drag −ṽ/t_relax joins the acceleration and u is held
//! on each particle's entropy A_i, u_i = A_i ρ_i^{γ−1}/(γ − 1), with du/dt = 0. A relaxation in
//! a rotating frame ([`Relaxation::frame`], set by the binary and spinning-star set-ups) adds
//! the centrifugal term of [`crate::corotating`] before the drag.
//!
//! Internal energy floor: a kick that would make u negative sets it to 0 (a cold particle; the
//! number of such events is counted in [`Simulation::floored`]). A non-finite value anywhere stops
//! the run with [`Error::Diverged`] naming the step and the particle.

use crate::boundary::{PeriodicBox, Smoothing};
use crate::eos::{pressure_and_sound_speed, EquationOfState, IdealGas, Isothermal, Polytropic};
use crate::error::{Error, Result};
use crate::exact_sum::{self, ExactSum};
use crate::gradh::{eta_for_neighbours, GradHOutput, GradHWorkspace};
use crate::gravity::Softening;
use crate::gravity::{compute_gravity_in, GravityOptions, GravityWorkspace};
use crate::halo::{Built, Halo, MarginStart, Neighbours};
use crate::hydro::{
    balsara_factors, density_and_velocity_gradients_in, hydro_forces_in, velocity_gradients_in,
    EnergyEquation, Formulation, GradHTerms, HydroInput, HydroOutput, Viscosity,
};
use crate::kernel::{KernelChoice, Tabulated, WendlandC4, M4};
use crate::math::norm2;
use crate::math::Vec3;
use crate::pairs::Workspace;
use crate::params::{EosSection, RunParameters, SmoothingMode, ViscositySection};
use crate::particles::Particles;
use crate::point_mass::PointMasses;
use crate::smoothing::{check_neighbour_number, starcrash_update};

/// Totals of one state.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Diagnostics {
    /// Time.
    pub time: f64,
    /// Kinetic energy Σ ½ m v².
    pub kinetic: f64,
    /// Internal energy Σ m u.
    pub internal: f64,
    /// Gravitational energy ½ Σ m φ (0 without gravity).
    pub potential: f64,
    /// Linear momentum Σ m v.
    pub momentum: Vec3,
    /// Angular momentum Σ m x × v.
    pub angular_momentum: Vec3,
}

impl Diagnostics {
    /// Total energy.
    pub fn total(&self) -> f64 {
        self.kinetic + self.internal + self.potential
    }

    /// Totals of `p` at time `time`: [`DiagnosticSums`] over every particle. Each total is the
    /// exactly rounded sum of its per-particle terms, independent of the order of the particles;
    /// the potential energy is NaN when `p.potential` and `p.mass` differ in length.
    pub fn of(p: &Particles, time: f64) -> Diagnostics {
        let mut sums = DiagnosticSums::default();
        sums.add_particles(p);
        sums.finish(time)
    }
}

/// The sums behind [`Diagnostics`], exact ([`ExactSum`]) so that they can be accumulated over
/// any part of the particles and merged in any order with the same result: Σ ½ m v², Σ m u,
/// Σ m φ, the three components of Σ m v and of Σ m x × v.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DiagnosticSums {
    kinetic: ExactSum,
    internal: ExactSum,
    potential: ExactSum,
    momentum: [ExactSum; 3],
    angular_momentum: [ExactSum; 3],
}

impl DiagnosticSums {
    /// Number of words of [`to_words`](Self::to_words): nine accumulators.
    pub const WORDS: usize = 9 * exact_sum::WORDS;

    /// Adds the terms of one particle of mass `m`, position `x`, velocity `v`, specific internal
    /// energy `u` and potential `phi`.
    pub fn add(&mut self, m: f64, x: &Vec3, v: &Vec3, u: f64, phi: f64) {
        self.kinetic.add(0.5 * m * (norm2(v)));
        self.internal.add(m * u);
        self.potential.add(m * phi);
        for k in 0..3 {
            self.momentum[k].add(m * v[k]);
        }
        self.angular_momentum[0].add(m * (x[1] * v[2] - x[2] * v[1]));
        self.angular_momentum[1].add(m * (x[2] * v[0] - x[0] * v[2]));
        self.angular_momentum[2].add(m * (x[0] * v[1] - x[1] * v[0]));
    }

    /// Adds the terms of every particle of `p`. Where `p.potential` and `p.mass` differ in length,
    /// the potential sum becomes NaN.
    pub fn add_particles(&mut self, p: &Particles) {
        let potential_ok = p.potential.len() == p.len();
        for i in 0..p.len() {
            let phi = if potential_ok { p.potential[i] } else { 0.0 };
            self.add(
                p.mass[i],
                &p.position[i],
                &p.velocity[i],
                p.internal_energy[i],
                phi,
            );
        }
        if !potential_ok {
            self.potential.add(f64::NAN);
        }
    }

    /// Adds the terms of every point mass of `pm` (no internal energy; their spins join the
    /// angular momentum).
    pub fn add_point_masses(&mut self, pm: &PointMasses) {
        for k in 0..pm.len() {
            self.add(
                pm.mass[k],
                &pm.position[k],
                &pm.velocity[k],
                0.0,
                pm.potential[k],
            );
            for c in 0..3 {
                self.angular_momentum[c].add(pm.spin[k][c]);
            }
        }
    }

    /// Adds the sums of `other` (exact).
    pub fn merge(&mut self, other: &DiagnosticSums) {
        for (a, b) in self.sums_mut().into_iter().zip(other.sums()) {
            a.merge(b);
        }
    }

    /// The nine accumulators as [`WORDS`](Self::WORDS) words (each [`ExactSum::to_words`], in the
    /// order kinetic, internal, potential, momentum x, y, z, angular momentum x, y, z).
    pub fn to_words(&self) -> Vec<u64> {
        self.sums().iter().flat_map(|s| s.to_words()).collect()
    }

    /// The sums of [`to_words`](Self::to_words). Errors: [`Error::LengthMismatch`] when `words`
    /// does not hold [`WORDS`](Self::WORDS) words, and those of [`ExactSum::from_words`].
    pub fn from_words(words: &[u64]) -> Result<DiagnosticSums> {
        if words.len() != Self::WORDS {
            return Err(Error::LengthMismatch {
                what: "diagnostic sums words",
                found: words.len(),
                expected: Self::WORDS,
            });
        }
        let mut d = DiagnosticSums::default();
        for (s, w) in d
            .sums_mut()
            .into_iter()
            .zip(words.chunks_exact(exact_sum::WORDS))
        {
            *s = ExactSum::from_words(w)?;
        }
        Ok(d)
    }

    /// The totals at time `time`: each sum rounded once, and the potential energy ½ Σ m φ.
    pub fn finish(&self, time: f64) -> Diagnostics {
        let value = |s: &[ExactSum; 3]| [s[0].value(), s[1].value(), s[2].value()];
        Diagnostics {
            time,
            kinetic: self.kinetic.value(),
            internal: self.internal.value(),
            potential: 0.5 * self.potential.value(),
            momentum: value(&self.momentum),
            angular_momentum: value(&self.angular_momentum),
        }
    }

    fn sums(&self) -> [&ExactSum; 9] {
        let [m0, m1, m2] = &self.momentum;
        let [a0, a1, a2] = &self.angular_momentum;
        [
            &self.kinetic,
            &self.internal,
            &self.potential,
            m0,
            m1,
            m2,
            a0,
            a1,
            a2,
        ]
    }

    fn sums_mut(&mut self) -> [&mut ExactSum; 9] {
        let [m0, m1, m2] = &mut self.momentum;
        let [a0, a1, a2] = &mut self.angular_momentum;
        [
            &mut self.kinetic,
            &mut self.internal,
            &mut self.potential,
            m0,
            m1,
            m2,
            a0,
            a1,
            a2,
        ]
    }
}

#[cfg(test)]
mod diagnostic_sums_tests {
    use super::*;
    use crate::exact_sum::exact_sum;
    use crate::gravity::potential_energy;

    /// Particles of mixed signs and magnitudes from a small xorshift generator.
    fn particles(n: usize) -> Particles {
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            let unit = (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
            unit * 10f64.powi((state % 9) as i32 - 4)
        };
        let mut p = Particles::zeroed(n);
        for i in 0..n {
            p.mass[i] = next().abs() + 1e-3;
            p.position[i] = [next(), next(), next()];
            p.velocity[i] = [next(), next(), next()];
            p.internal_energy[i] = next().abs();
            p.potential[i] = -next().abs();
        }
        p
    }

    #[test]
    fn totals_are_the_exact_sums_of_the_particle_terms() {
        let p = particles(500);
        let d = Diagnostics::of(&p, 2.5);
        let sum = |f: &dyn Fn(usize) -> f64| exact_sum((0..p.len()).map(f));
        let (m, x, v) = (&p.mass, &p.position, &p.velocity);
        assert_eq!(d.time, 2.5);
        assert_eq!(d.kinetic, sum(&|i| 0.5 * m[i] * norm2(&v[i])));
        assert_eq!(d.internal, sum(&|i| m[i] * p.internal_energy[i]));
        assert_eq!(d.potential, potential_energy(m, &p.potential).unwrap());
        assert_eq!(d.potential, 0.5 * sum(&|i| m[i] * p.potential[i]));
        for k in 0..3 {
            assert_eq!(d.momentum[k], sum(&|i| m[i] * v[i][k]));
        }
        assert_eq!(
            d.angular_momentum[2],
            sum(&|i| m[i] * (x[i][0] * v[i][1] - x[i][1] * v[i][0]))
        );
        // Close to the plain sums in index order.
        let plain: f64 = (0..p.len()).map(|i| 0.5 * m[i] * norm2(&v[i])).sum();
        assert!((plain - d.kinetic).abs() <= 1e-12 * d.kinetic);
    }

    #[test]
    fn parts_merged_in_any_order_give_the_same_bits() {
        let p = particles(1000);
        let whole = Diagnostics::of(&p, 1.0);
        // Parts in reverse order, each through words as between ranks.
        let mut merged = DiagnosticSums::default();
        for part in [700..1000, 0..1, 350..700, 1..350] {
            let mut s = DiagnosticSums::default();
            for i in part.rev() {
                s.add(
                    p.mass[i],
                    &p.position[i],
                    &p.velocity[i],
                    p.internal_energy[i],
                    p.potential[i],
                );
            }
            let words = s.to_words();
            assert_eq!(words.len(), DiagnosticSums::WORDS);
            merged.merge(&DiagnosticSums::from_words(&words).unwrap());
        }
        assert_eq!(merged.finish(1.0), whole);
        let mut all = DiagnosticSums::default();
        all.add_particles(&p);
        assert_eq!(merged, all);
    }

    #[test]
    fn a_potential_of_another_length_gives_a_nan_potential_energy() {
        let mut p = particles(10);
        p.potential.pop();
        let d = Diagnostics::of(&p, 0.0);
        assert!(d.potential.is_nan());
        assert!(d.kinetic.is_finite() && d.kinetic > 0.0);
    }

    #[test]
    fn words_of_the_wrong_length_are_an_error() {
        let words = DiagnosticSums::default().to_words();
        match DiagnosticSums::from_words(&words[..words.len() - 1]) {
            Err(Error::LengthMismatch {
                what,
                found,
                expected,
            }) => {
                assert_eq!(what, "diagnostic sums words");
                assert_eq!((found, expected), (words.len() - 1, DiagnosticSums::WORDS));
            }
            other => panic!("{other:?}"),
        }
        let mut bad = words;
        bad[exact_sum::WORDS + 2] = u64::MAX;
        assert!(matches!(
            DiagnosticSums::from_words(&bad),
            Err(Error::Communication { .. })
        ));
    }

    #[test]
    fn the_floor_energy_does_not_depend_on_the_order_of_the_particles() {
        let us = [-1e-3, -2.5e10, -3.0, 4.0, -1e-9, -2.5e10];
        let masses = [1.0, 1e-7, 3.0, 1.0, 2.0, 1e-7];
        let floor = |order: &[usize]| {
            let (mut floored, mut created) = (0, ExactSum::new());
            for &i in order {
                let u = floor_u(us[i], masses[i], &mut floored, &mut created);
                assert!(u >= 0.0);
            }
            (floored, created.value())
        };
        let forward = floor(&[0, 1, 2, 3, 4, 5]);
        assert_eq!(forward.0, 5);
        assert_eq!(forward, floor(&[5, 3, 1, 4, 2, 0]));
        assert_eq!(forward.1, exact_sum([1e-3, 2.5e3, 9.0, 2e-9, 2.5e3]));
    }
}

/// The physics of a run: from the parameters ([`Physics::from_params`]) or built with
/// [`Physics::new`] and the `with_…` methods (fields may be added: build it that way outside the
/// library).
#[non_exhaustive]
pub struct Physics {
    /// Kernel.
    pub kernel: KernelChoice,
    /// N_N.
    pub neighbours: usize,
    /// How h follows the flow.
    pub smoothing: SmoothingMode,
    /// Equation of state.
    pub eos: Box<dyn EquationOfState>,
    /// Artificial viscosity.
    pub viscosity: Viscosity,
    /// The box (all axes open when the parameters give none).
    pub boundary: Option<PeriodicBox>,
    /// Courant factor.
    pub courant: f64,
    /// Acceleration factor.
    pub acceleration: f64,
    /// Self-gravity, if any.
    pub gravity: Option<GravityOptions>,
    /// Relaxation, if any.
    pub relaxation: Option<Relaxation>,
    /// How density, h and forces are formed.
    pub formulation: Formulation,
    /// Which pressure heats a particle.
    pub energy_equation: EnergyEquation,
}

/// StarSmasher's drag relaxation (nrelax = 1; Rasio & Shapiro 1992, §2.3): a drag −ṽ/t_relax and u
/// held on each particle's entropy u = A ρ^{γ−1}/(γ − 1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Relaxation {
    /// The drag time t_relax.
    pub damping_time: f64,
    /// The γ of the entropy.
    pub gamma: f64,
    /// The frame: inertial (drag only), or rotating with its centrifugal term
    /// ([`crate::corotating`]; StarSmasher's nrelax = 2 and `omega_spin`).
    pub frame: crate::corotating::Frame,
}

impl Physics {
    /// `kernel`, `eos` and N_N = `neighbours`, with the defaults of a parameter file for the rest:
    /// exact smoothing lengths, Monaghan–Balsara viscosity (α = 1, β = 2), open boundaries,
    /// Courant and acceleration factors 0.3, no gravity, no relaxation, the gather-scatter
    /// formulation with the own-pressure energy equation.
    pub fn new(kernel: KernelChoice, eos: Box<dyn EquationOfState>, neighbours: usize) -> Physics {
        Physics {
            kernel,
            neighbours,
            smoothing: SmoothingMode::Exact,
            eos,
            viscosity: Viscosity::default(),
            boundary: None,
            courant: 0.3,
            acceleration: 0.3,
            gravity: None,
            relaxation: None,
            formulation: Formulation::default(),
            energy_equation: EnergyEquation::default(),
        }
    }

    /// With the formulation `formulation`.
    pub fn with_formulation(mut self, formulation: Formulation) -> Physics {
        self.formulation = formulation;
        self
    }

    /// With the energy equation `energy_equation`.
    pub fn with_energy_equation(mut self, energy_equation: EnergyEquation) -> Physics {
        self.energy_equation = energy_equation;
        self
    }

    /// With smoothing-length mode `smoothing`.
    pub fn with_smoothing(mut self, smoothing: SmoothingMode) -> Physics {
        self.smoothing = smoothing;
        self
    }

    /// With artificial viscosity `viscosity`.
    pub fn with_viscosity(mut self, viscosity: Viscosity) -> Physics {
        self.viscosity = viscosity;
        self
    }

    /// With the box `boundary` (`None`: open).
    pub fn with_boundary(mut self, boundary: Option<PeriodicBox>) -> Physics {
        self.boundary = boundary;
        self
    }

    /// With the Courant factor C and the acceleration factor C_a of the time step.
    pub fn with_time_step_factors(mut self, courant: f64, acceleration: f64) -> Physics {
        self.courant = courant;
        self.acceleration = acceleration;
        self
    }

    /// With self-gravity `gravity` (`None`: none).
    pub fn with_gravity(mut self, gravity: Option<GravityOptions>) -> Physics {
        self.gravity = gravity;
        self
    }

    /// With relaxation `relaxation` (`None`: a free run).
    pub fn with_relaxation(mut self, relaxation: Option<Relaxation>) -> Physics {
        self.relaxation = relaxation;
        self
    }

    /// The physics named by `params`.
    pub fn from_params(params: &RunParameters) -> Result<Physics> {
        let eos: Box<dyn EquationOfState> = match params.eos {
            EosSection::Ideal { gamma } => Box::new(IdealGas::new(gamma)?),
            EosSection::Isothermal { sound_speed } => Box::new(Isothermal::new(sound_speed)?),
            EosSection::Polytropic { k, gamma } => Box::new(Polytropic::new(k, gamma)?),
        };
        let viscosity = match params.viscosity {
            ViscositySection::Balsara { alpha, beta } => Viscosity::MonaghanBalsara { alpha, beta },
            ViscositySection::Monaghan { alpha, beta } => Viscosity::Monaghan { alpha, beta },
            ViscositySection::Off => Viscosity::Off,
        };
        let b = &params.boundary;
        let boundary = match (b.lo, b.hi) {
            (Some(lo), Some(hi)) if b.periodic.iter().any(|&p| p) => {
                Some(PeriodicBox::new(lo, hi, b.periodic)?)
            }
            _ => None,
        };
        let kernel = params.sph.kernel;
        let gravity = params.gravity.as_ref().map(|g| g.options(kernel));
        let relaxation = match (&params.relaxation, &params.eos) {
            (Some(r), EosSection::Ideal { gamma }) => Some(Relaxation {
                damping_time: r.damping_time,
                gamma: *gamma,
                frame: crate::corotating::Frame::Inertial,
            }),
            (Some(_), _) => {
                return Err(Error::InvalidParameter {
                    name: "eos.kind".into(),
                    message: "relaxation needs an ideal gas".into(),
                })
            }
            (None, _) => None,
        };
        Ok(Physics::new(kernel, eos, params.sph.neighbours)
            .with_smoothing(params.sph.smoothing)
            .with_viscosity(viscosity)
            .with_boundary(boundary)
            .with_time_step_factors(params.run.courant, params.run.acceleration)
            .with_gravity(gravity)
            .with_relaxation(relaxation)
            .with_formulation(params.sph.formulation_for(params.gravity.is_some()))
            .with_energy_equation(params.sph.energy_equation))
    }
}

/// A simulation in progress.
pub struct Simulation {
    /// The physics.
    pub physics: Physics,
    /// The particles (accelerations and du/dt hold the rates of the current state).
    pub particles: Particles,
    /// Time.
    pub time: f64,
    /// Steps taken.
    pub step: u64,
    /// Largest signal speed of each particle in the last rate evaluation.
    pub signal_speed: Vec<f64>,
    /// Pressure of each particle in the last rate evaluation.
    pub pressure: Vec<f64>,
    /// Times a kick would have made u negative and the floor u = 0 was applied.
    pub floored: u64,
    /// Energy the floor has created, Σ m_i |u_i| over the floored kicks (exactly rounded, the
    /// same for any order of the particles; set after each kick).
    pub floor_energy: f64,
    /// The exact sum behind [`floor_energy`](Self::floor_energy).
    floor_sum: ExactSum,
    /// Wall-clock seconds of the stages of the last rate evaluation and step.
    pub timings: StepTimings,
    /// The entropy A_i = (γ − 1) u_i / ρ_i^{γ−1} each particle is held on while relaxing (empty
    /// otherwise).
    pub entropy: Vec<f64>,
    initialised_h: bool,
    /// The point masses (accelerations and potentials of the current state).
    pub point_masses: PointMasses,
    /// Energy that accretion has taken out of the gas and the point masses so far, the change of
    /// the total energy [`Diagnostics::total`] over each accretion (exactly rounded): the total
    /// energy plus this is what the integrator conserves.
    pub accreted_energy: f64,
    /// The exact sum behind [`accreted_energy`](Self::accreted_energy).
    accreted_sum: ExactSum,
    /// The gas particles that the point masses absorbed in the last step, by their indices
    /// before it (ascending); the others kept their order.
    pub absorbed: Vec<usize>,
    /// Per-step buffers reused from step to step.
    scratch: StepScratch,
}

/// Wall-clock seconds of the stages of one step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepTimings {
    /// The halo (periodic images), the tree over own + halo particles, the smoothing lengths, and
    /// the density with ∇·v and |∇×v| summed in the same pass.
    pub density: f64,
    /// Of [`density`](Self::density): the halo, the tree and the smoothing lengths (with the
    /// margin rounds of a periodic halo); not counted again in [`total`](Self::total).
    pub smoothing: f64,
    /// Equation of state.
    pub eos: f64,
    /// Filling the halo copies of the density (periodic boxes; the other columns' fills are
    /// counted in their stages).
    pub ghosts: f64,
    /// The Balsara factors.
    pub gradients: f64,
    /// Hydro accelerations and du/dt.
    pub forces: f64,
    /// Self-gravity (tree build and walk, or the direct sum).
    pub gravity: f64,
    /// Kicks, drift and checks.
    pub kick_drift: f64,
}

impl StepTimings {
    /// Sum of the stages.
    pub fn total(&self) -> f64 {
        self.density
            + self.eos
            + self.ghosts
            + self.gradients
            + self.forces
            + self.gravity
            + self.kick_drift
    }
}

impl Simulation {
    /// A simulation of `particles`; computes the rates of the initial state. Checks the
    /// particles (finite positions, m > 0, u ≥ 0, inside the box on periodic axes). When relaxing,
    /// each particle's entropy A_i comes from its initial u and ρ as given (a star set-up gives
    /// the profile's ρ; where ρ ≤ 0, the SPH density of the first evaluation is used).
    pub fn new(physics: Physics, particles: Particles) -> Result<Simulation> {
        Simulation::with_point_masses(physics, particles, PointMasses::new())
    }

    /// [`new`](Self::new) with the point masses `point_masses` (their accelerations and
    /// potentials are computed with the gas rates).
    ///
    /// # Errors
    /// Those of [`new`](Self::new) and [`PointMasses::validate`]; [`Error::InvalidParameter`]
    /// naming `gravity` when there are point masses but no self-gravity, or `box` when there are
    /// point masses in a periodic box (not supported).
    pub fn with_point_masses(
        physics: Physics,
        particles: Particles,
        point_masses: PointMasses,
    ) -> Result<Simulation> {
        check_point_masses(&physics, &point_masses)?;
        particles.validate_for_run()?;
        if let Some(b) = &physics.boundary {
            b.check_inside(&particles.position)?;
        }
        check_neighbour_number(physics.neighbours, particles.len())?;
        let n = particles.len();
        let mut sim = Simulation {
            physics,
            particles,
            time: 0.0,
            step: 0,
            signal_speed: vec![0.0; n],
            pressure: vec![0.0; n],
            floored: 0,
            floor_energy: 0.0,
            floor_sum: ExactSum::new(),
            timings: StepTimings::default(),
            entropy: Vec::new(),
            initialised_h: false,
            point_masses,
            accreted_energy: 0.0,
            accreted_sum: ExactSum::new(),
            absorbed: Vec::new(),
            scratch: StepScratch::default(),
        };
        sim.scratch.pm_v_pred = sim.point_masses.velocity.clone();
        let given_density = sim.particles.density.clone();
        let (v, u) = (
            sim.particles.velocity.clone(),
            sim.particles.internal_energy.clone(),
        );
        if let Some(Relaxation { gamma, .. }) = sim.physics.relaxation {
            // A first pass for the SPH density where the input has none.
            if given_density.iter().any(|&rho| !(rho > 0.0)) {
                sim.compute_rates(&v, &u)?;
            }
            let p = &sim.particles;
            sim.entropy = (0..n)
                .map(|i| {
                    let rho = if given_density[i] > 0.0 && given_density[i].is_finite() {
                        given_density[i]
                    } else {
                        p.density[i]
                    };
                    (gamma - 1.0) * p.internal_energy[i] / rho.powf(gamma - 1.0)
                })
                .collect();
        }
        sim.compute_rates(&v, &u)?;
        Ok(sim)
    }

    /// The simulation of a checkpoint `c` of a run with physics `physics` (the same parameters),
    /// ready for its next step: the particles, time, step, rates, entropy and floor sum as they
    /// were (nothing is recomputed). Checks that every column has the particles' length and that
    /// N_N fits them.
    ///
    /// # Errors
    /// [`Error::LengthMismatch`] for a column of another length; [`Error::TooFewParticles`].
    pub fn restore(physics: Physics, c: &crate::checkpoint::Checkpoint<'_>) -> Result<Simulation> {
        let particles = c.particles.clone().into_owned();
        particles.check_lengths()?;
        let n = particles.len();
        crate::error::check_lengths(
            n,
            &[
                ("signal_speed", c.signal_speed.len()),
                ("pressure", c.pressure.len()),
            ],
        )?;
        if physics.relaxation.is_some() {
            crate::error::check_lengths(n, &[("entropy", c.entropy.len())])?;
        }
        check_neighbour_number(physics.neighbours, n)?;
        let point_masses = c.point_masses.clone().into_owned();
        point_masses.check_lengths()?;
        check_point_masses(&physics, &point_masses)?;
        Ok(Simulation {
            physics,
            particles,
            time: c.time,
            step: c.step,
            signal_speed: c.signal_speed.to_vec(),
            pressure: c.pressure.to_vec(),
            floored: c.floored,
            floor_energy: c.floor_sum.value(),
            floor_sum: c.floor_sum.clone(),
            timings: StepTimings::default(),
            entropy: c.entropy.to_vec(),
            initialised_h: true,
            point_masses,
            accreted_energy: c.accreted_sum.value(),
            accreted_sum: c.accreted_sum.clone(),
            absorbed: Vec::new(),
            scratch: StepScratch::default(),
        })
    }

    /// Totals of the current state.
    pub fn diagnostics(&self) -> Diagnostics {
        let mut sums = DiagnosticSums::default();
        sums.add_particles(&self.particles);
        sums.add_point_masses(&self.point_masses);
        sums.finish(self.time)
    }

    /// The exact sum behind `accreted_energy`.
    pub fn accreted_sum(&self) -> &ExactSum {
        &self.accreted_sum
    }

    /// The time step the current rates allow: min_i [C h_i / v_sig,i, C_a √(h_i/|a_i|)], and
    /// with point masses the limits of
    /// [`point_mass_step`](crate::gravity::point_mass::point_mass_step).
    pub fn allowed_dt(&self) -> f64 {
        let p = &self.particles;
        let gas = allowed_step(
            &self.physics,
            &p.smoothing_length,
            &self.signal_speed,
            &p.acceleration,
        );
        let pm = &self.point_masses;
        match &self.physics.gravity {
            Some(g) if !pm.is_empty() => gas.min(crate::gravity::point_mass::point_mass_step(
                self.physics.acceleration,
                g.gravitational_constant,
                &pm.position,
                &pm.mass,
                &pm.softening,
                &pm.acceleration,
            )),
            _ => gas,
        }
    }

    /// Advances by one kick-drift-kick step of `dt` (see the module docs).
    pub fn advance(&mut self, dt: f64) -> Result<()> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(Error::InvalidParameter {
                name: "dt".into(),
                message: format!(
                    "step {}: time step {dt} is not finite and > 0",
                    self.step + 1
                ),
            });
        }
        let n = self.particles.len();
        let half = 0.5 * dt;
        let clock = std::time::Instant::now();
        let mut v_pred = std::mem::take(&mut self.scratch.v_pred);
        let mut u_pred = std::mem::take(&mut self.scratch.u_pred);
        v_pred.resize(n, [0.0; 3]);
        u_pred.resize(n, 0.0);
        let mut floors = (self.floored, std::mem::take(&mut self.floor_sum));
        kick_drift(
            &mut self.particles,
            dt,
            self.physics.boundary.as_ref(),
            &mut v_pred,
            &mut u_pred,
            &mut floors,
        );
        (self.floored, self.floor_sum) = floors;
        self.floor_energy = self.floor_sum.value();
        let mut pm_v_pred = std::mem::take(&mut self.scratch.pm_v_pred);
        kick_drift_point_masses(&mut self.point_masses, dt, &mut pm_v_pred);
        self.step += 1;
        self.absorbed.clear();
        self.check_finite()?;
        let drift_seconds = clock.elapsed().as_secs_f64();
        let step = self.step;
        // A value the rates cannot take (a NaN, an overflowing pressure) is the run diverging at
        // this step.
        self.scratch.pm_v_pred = pm_v_pred;
        let rates = self.compute_rates(&v_pred, &u_pred);
        self.scratch.v_pred = v_pred;
        self.scratch.u_pred = u_pred;
        rates.map_err(diverged_at(step))?;
        let clock = std::time::Instant::now();
        let mut floors = (self.floored, std::mem::take(&mut self.floor_sum));
        kick(&mut self.particles, half, &mut floors);
        (self.floored, self.floor_sum) = floors;
        self.floor_energy = self.floor_sum.value();
        kick_point_masses(&mut self.point_masses, half);
        self.time += dt;
        let checked = self.check_finite();
        self.timings.kick_drift = drift_seconds + clock.elapsed().as_secs_f64();
        checked?;
        self.accrete().map_err(diverged_at(step))
    }

    /// Accretion at the end of a step: every gas particle inside a point mass's accretion radius
    /// and bound to it is absorbed by the most bound such point mass
    /// ([`crate::point_mass::accretor`], decided on the state at the end of the step, then
    /// absorbed in index order with [`crate::point_mass::absorb`]); the absorbed particles are
    /// removed (the others keep their order, their indices are in
    /// [`absorbed`](Self::absorbed)), the rates of the new state computed, and the change of the
    /// total energy added to [`accreted_energy`](Self::accreted_energy).
    fn accrete(&mut self) -> Result<()> {
        let Some(g) = self
            .physics
            .gravity
            .as_ref()
            .map(|g| g.gravitational_constant)
        else {
            return Ok(());
        };
        let pm = &self.point_masses;
        if !pm.accretion_radius.iter().any(|&r| r > 0.0) {
            return Ok(());
        }
        let p = &self.particles;
        let targets: Vec<(usize, usize)> = (0..p.len())
            .filter_map(|j| {
                crate::point_mass::accretor(pm, g, &p.position[j], &p.velocity[j]).map(|k| (j, k))
            })
            .collect();
        if targets.is_empty() {
            return Ok(());
        }
        let n_left = p.len() - targets.len();
        check_neighbour_number(self.physics.neighbours, n_left)?;
        let before = self.diagnostics().total();
        for &(j, k) in &targets {
            let p = &self.particles;
            crate::point_mass::absorb(
                &mut self.point_masses,
                k,
                p.mass[j],
                &p.position[j],
                &p.velocity[j],
            );
        }
        self.absorbed = targets.iter().map(|&(j, _)| j).collect();
        let mut keep = vec![true; self.particles.len()];
        for &j in &self.absorbed {
            keep[j] = false;
        }
        retain_particles(&mut self.particles, &keep);
        retain(&mut self.signal_speed, &keep);
        retain(&mut self.pressure, &keep);
        if self.entropy.len() == keep.len() {
            retain(&mut self.entropy, &keep);
        }
        let (v, u) = (
            self.particles.velocity.clone(),
            self.particles.internal_energy.clone(),
        );
        let pm_v = self.point_masses.velocity.clone();
        self.scratch.pm_v_pred = pm_v;
        self.compute_rates(&v, &u)?;
        let after = self.diagnostics().total();
        self.accreted_sum.add(before);
        self.accreted_sum.add(-after);
        self.accreted_energy = self.accreted_sum.value();
        Ok(())
    }

    fn check_finite(&self) -> Result<()> {
        let p = &self.particles;
        for i in 0..p.len() {
            if let Some((field, value)) = non_finite(p, i) {
                return Err(Error::Diverged {
                    step: self.step,
                    index: i,
                    field,
                    value,
                });
            }
        }
        let pm = &self.point_masses;
        for k in 0..pm.len() {
            let fields: [(&'static str, f64); 6] = [
                ("point mass x", pm.position[k][0]),
                ("point mass y", pm.position[k][1]),
                ("point mass z", pm.position[k][2]),
                ("point mass vx", pm.velocity[k][0]),
                ("point mass vy", pm.velocity[k][1]),
                ("point mass vz", pm.velocity[k][2]),
            ];
            if let Some((field, value)) = fields.into_iter().find(|(_, v)| !v.is_finite()) {
                return Err(Error::Diverged {
                    step: self.step,
                    index: k,
                    field,
                    value,
                });
            }
        }
        Ok(())
    }

    /// Smoothing lengths, density, pressure, sound speed, velocity gradients, accelerations and
    /// du/dt of the current positions, with velocities `v` and internal energies `u` (the values
    /// predicted to the current time).
    pub fn compute_rates(&mut self, v: &[Vec3], u: &[f64]) -> Result<()> {
        match self.physics.kernel {
            KernelChoice::M4 => self.rates(&M4, v, u),
            KernelChoice::M4Table => self.rates(&Tabulated::default_for(M4), v, u),
            KernelChoice::WendlandC4 => self.rates(&WendlandC4, v, u),
        }
    }

    /// The rates of one step (see [`compute_rates`](Self::compute_rates)), on one halo and one
    /// tree over own + halo particles (ARCHITECTURE.md, one step): h solve, density with ∇·v and
    /// |∇×v|, EOS, Balsara factors and forces all use them; the halo copies of each column are
    /// filled from their sources once the own values are known.
    fn rates<K: Softening>(&mut self, kernel: &K, v: &[Vec3], u: &[f64]) -> Result<()> {
        let phys = &self.physics;
        let p = &mut self.particles;
        let sc = &mut self.scratch;
        let n = p.len();
        let mut timings = StepTimings::default();
        let mut clock = std::time::Instant::now();
        let mut lap = || {
            let now = std::time::Instant::now();
            let s = (now - clock).as_secs_f64();
            clock = now;
            s
        };
        let grad_h = phys.formulation == Formulation::GradH;
        // The gather-scatter formulation sets h for N_N neighbours (exactly, or by the StarCrash
        // update); the grad-h one solves h with ρ below, from the previous step's h, or on the
        // first evaluation from the exact-N_N h.
        let exact = !self.initialised_h || (!grad_h && phys.smoothing == SmoothingMode::Exact);
        if !exact && !grad_h {
            starcrash_update(&mut p.smoothing_length, &p.neighbour_count, phys.neighbours)?;
        }
        // The halo, the tree over own + halo particles and the smoothing lengths. After the first
        // step the previous h starts the exact solve and sets the first periodic margin (neither
        // changes h, only the cost).
        let (smoothing, warm) = if exact {
            (Smoothing::Neighbours(phys.neighbours), self.initialised_h)
        } else {
            (Smoothing::Fixed, false)
        };
        let start = if self.initialised_h {
            MarginStart::PreviousMax(p.smoothing_length.iter().copied().fold(0.0, f64::max))
        } else {
            MarginStart::MeanDensity
        };
        sc.h.clear();
        sc.h.extend_from_slice(&p.smoothing_length);
        if grad_h && !exact {
            // The halo's margin (periodic boxes) from h grown by the allowed growth of a step;
            // the solve below starts from the unscaled h.
            for h in &mut sc.h {
                *h *= crate::halo::MARGIN_GROWTH;
            }
        }
        let smoothing_clock = std::time::Instant::now();
        let mut built = sc.neighbours.build(
            phys.boundary.as_ref(),
            &p.position,
            smoothing,
            start,
            warm,
            kernel.support(),
            &mut sc.h,
        )?;
        if exact {
            p.smoothing_length.copy_from_slice(&sc.h[..n]);
        }
        halo_resize_all(built.halo, &mut sc.dc);
        if grad_h {
            let g = phys.gravity.as_ref().map(|g| g.gravitational_constant);
            let eta = eta_for_neighbours(phys.neighbours, kernel.support());
            let mut rounds = 0;
            loop {
                rounds += 1;
                let halo = built.halo;
                halo.extend_into(&p.mass, &mut sc.mass)?;
                sc.h[..n].copy_from_slice(&p.smoothing_length);
                crate::gradh::solve(
                    &mut sc.gradh,
                    kernel,
                    built.tree,
                    &sc.mass,
                    eta,
                    n,
                    g,
                    GradHOutput {
                        h: &mut sc.h,
                        density: &mut sc.dc.density,
                        omega: &mut sc.dc.omega,
                        gravity: &mut sc.dc.zeta,
                        count: &mut sc.dc.count,
                    },
                )
                .map_err(|e| own_index(halo, e))?;
                let h_max = sc.h[..n].iter().copied().fold(0.0, f64::max);
                if halo.is_empty() || kernel.support() * h_max <= halo.margin() {
                    break;
                }
                if rounds >= crate::halo::MAX_ROUNDS {
                    // Never used with a halo too thin for its h: an error, as the halo's own
                    // rounds give (halo::Neighbours::build).
                    return Err(Error::InvalidParameter {
                        name: "box".into(),
                        message: format!(
                            "the ghost margin {} did not reach the grad-h support {} after {} rounds",
                            halo.margin(),
                            kernel.support() * h_max,
                            crate::halo::MAX_ROUNDS
                        ),
                    });
                }
                // The margin fell short of a grown h: a wider halo, solved again from this h.
                p.smoothing_length.copy_from_slice(&sc.h[..n]);
                sc.h.truncate(n);
                for h in &mut sc.h {
                    *h *= crate::halo::MARGIN_GROWTH;
                }
                built = sc.neighbours.build(
                    phys.boundary.as_ref(),
                    &p.position,
                    Smoothing::Fixed,
                    start,
                    false,
                    kernel.support(),
                    &mut sc.h,
                )?;
                halo_resize_all(built.halo, &mut sc.dc);
            }
            p.smoothing_length.copy_from_slice(&sc.h[..n]);
            let halo = built.halo;
            for column in [
                &mut sc.h,
                &mut sc.dc.density,
                &mut sc.dc.omega,
                &mut sc.dc.zeta,
            ] {
                halo.fill(column)?;
            }
            halo.fill(&mut sc.dc.count)?;
        }
        let Built { halo, tree, .. } = built;
        timings.smoothing = smoothing_clock.elapsed().as_secs_f64();
        let own = |e: Error| own_index(halo, e);
        if !grad_h {
            // (The grad-h solve above extended the masses into this halo already.)
            halo.extend_into(&p.mass, &mut sc.mass)?;
        }
        halo.extend_into(v, &mut sc.velocity)?;
        if grad_h {
            // ∇·v and |∇×v| for the Balsara factors, with the grad-h ρ and h.
            velocity_gradients_in(
                &mut sc.pairs,
                kernel,
                tree,
                &sc.mass,
                &sc.h,
                &sc.dc.density,
                &sc.velocity,
                &mut sc.dc.divergence,
                &mut sc.dc.curl,
            )
            .map_err(own)?;
        } else {
            // ∇·v and |∇×v| need ρ_i only, so they are summed in the density's walk over the
            // pairs (the halo's rows are summed too and replaced by their sources' values).
            density_and_velocity_gradients_in(
                &mut sc.pairs,
                kernel,
                tree,
                &sc.mass,
                &sc.h,
                &sc.velocity,
                &mut sc.dc.density,
                &mut sc.dc.count,
                &mut sc.dc.divergence,
                &mut sc.dc.curl,
            )
            .map_err(own)?;
        }
        p.density.copy_from_slice(&sc.dc.density[..n]);
        p.neighbour_count.copy_from_slice(&sc.dc.count[..n]);
        self.initialised_h = true;
        timings.density = lap();
        if !grad_h {
            // (The grad-h path filled the halo's density with h, Ω and ζ above.)
            halo.fill(&mut sc.dc.density)?;
        }
        timings.ghosts = lap();
        // Relaxation: u on each particle's entropy at the new density (Rasio & Shapiro 1992, §2.3).
        let u = match phys.relaxation {
            Some(Relaxation { gamma, .. }) if self.entropy.len() == n => {
                sc.held_u.clear();
                sc.held_u.extend(
                    (0..n)
                        .map(|i| self.entropy[i] * p.density[i].powf(gamma - 1.0) / (gamma - 1.0)),
                );
                p.internal_energy.copy_from_slice(&sc.held_u);
                &sc.held_u[..]
            }
            _ => u,
        };
        halo.resize(&mut sc.pressure, 0.0);
        halo.resize(&mut sc.sound_speed, 0.0);
        pressure_and_sound_speed(
            phys.eos.as_ref(),
            &p.density,
            u,
            &mut sc.pressure[..n],
            &mut sc.sound_speed[..n],
        )?;
        halo.fill(&mut sc.pressure)?;
        halo.fill(&mut sc.sound_speed)?;
        timings.eos = lap();

        sc.balsara.clear();
        halo.resize(&mut sc.balsara, 1.0);
        if phys.viscosity.uses_balsara() {
            balsara_factors(
                &sc.dc.divergence[..n],
                &sc.dc.curl[..n],
                &sc.sound_speed[..n],
                &p.smoothing_length,
                &mut sc.balsara[..n],
            )?;
            halo.fill(&mut sc.balsara)?;
        }
        p.velocity_divergence
            .copy_from_slice(&sc.dc.divergence[..n]);
        timings.gradients = lap();
        halo.resize(&mut sc.acceleration, [0.0; 3]);
        halo.resize(&mut sc.energy_rate, 0.0);
        halo.resize(&mut sc.signal_speed, 0.0);
        let terms = grad_h.then(|| GradHTerms {
            omega: &sc.dc.omega,
            gravity: if phys.gravity.is_some() {
                &sc.dc.zeta
            } else {
                &[]
            },
        });
        let input = HydroInput::new(
            &sc.mass,
            &sc.h,
            &sc.dc.density,
            &sc.velocity,
            &sc.pressure,
            &sc.sound_speed,
            &sc.balsara,
        )
        .with_grad_h(terms)
        .with_energy_equation(phys.energy_equation);
        let mut out = HydroOutput {
            acceleration: &mut sc.acceleration,
            internal_energy_rate: &mut sc.energy_rate,
            max_signal_speed: &mut sc.signal_speed,
        };
        hydro_forces_in(
            &mut sc.pairs,
            kernel,
            tree,
            &input,
            phys.viscosity,
            &mut out,
        )
        .map_err(own)?;
        p.acceleration.copy_from_slice(&sc.acceleration[..n]);
        p.internal_energy_rate.copy_from_slice(&sc.energy_rate[..n]);
        self.signal_speed.copy_from_slice(&sc.signal_speed[..n]);
        self.pressure.copy_from_slice(&sc.pressure[..n]);
        timings.forces = lap();
        if let Some(g) = &phys.gravity {
            sc.gravity_acceleration.clear();
            sc.gravity_acceleration.resize(n, [0.0; 3]);
            compute_gravity_in(
                &mut sc.gravity,
                g,
                &p.position,
                &p.mass,
                &p.smoothing_length,
                &mut sc.gravity_acceleration,
                &mut p.potential,
            )?;
            let pm = &mut self.point_masses;
            if !pm.is_empty() {
                add_point_mass_gravity_of(g, p, pm, &mut sc.gravity_acceleration)?;
            }
            for (a, ag) in p.acceleration.iter_mut().zip(&sc.gravity_acceleration) {
                for k in 0..3 {
                    a[k] += ag[k];
                }
            }
        }
        timings.gravity = lap();
        if let Some(r) = self.physics.relaxation.as_mut() {
            // A rotating frame's centrifugal term, its Ω² (corotating) from gravity + pressure.
            crate::corotating::add_frame_acceleration(
                &mut r.frame,
                &p.star,
                &p.mass,
                &p.position,
                &mut p.acceleration,
            )?;
        }
        if let Some(Relaxation { damping_time, .. }) = self.physics.relaxation {
            // StarSmasher's drag (nrelax = 1): a_i ← a_i − ṽ_i / t_relax; u is held, du/dt = 0.
            for i in 0..n {
                for k in 0..3 {
                    p.acceleration[i][k] -= v[i][k] / damping_time;
                }
            }
            p.internal_energy_rate.fill(0.0);
            let pm = &mut self.point_masses;
            if sc.pm_v_pred.len() == pm.len() {
                for k in 0..pm.len() {
                    for c in 0..3 {
                        pm.acceleration[k][c] -= sc.pm_v_pred[k][c] / damping_time;
                    }
                }
            }
        }
        self.timings = timings;
        Ok(())
    }
}

/// Resizes the extended columns the density stage writes to the halo's size.
fn halo_resize_all(halo: &Halo, c: &mut DensityColumns) {
    for column in [
        &mut c.density,
        &mut c.divergence,
        &mut c.curl,
        &mut c.omega,
        &mut c.zeta,
    ] {
        halo.resize(column, 0.0);
    }
    halo.resize(&mut c.count, 0);
}

/// The extended columns of the density stage.
#[derive(Debug, Default)]
struct DensityColumns {
    density: Vec<f64>,
    count: Vec<u32>,
    divergence: Vec<f64>,
    curl: Vec<f64>,
    omega: Vec<f64>,
    zeta: Vec<f64>,
}

/// `e` with a particle index of the extended set (own + halo) replaced by its own particle's.
fn own_index(halo: &Halo, e: Error) -> Error {
    match e {
        Error::InvalidParticle {
            index,
            field,
            value,
            reason,
        } => Error::InvalidParticle {
            index: halo.owner(index),
            field,
            value,
            reason,
        },
        e => e,
    }
}

/// The per-step buffers of [`Simulation`], kept from step to step: the halo and its tree, and
/// every per-particle column of a step (own + halo entries where a pass runs over both). Once
/// they have grown to the largest size seen, a step allocates nothing proportional to N here.
#[derive(Debug, Default)]
struct StepScratch {
    neighbours: Neighbours,
    /// The pair loop's tree-order columns and outputs (density, gradients, forces).
    pairs: Workspace,
    /// The gravity tree and its buffers.
    gravity: GravityWorkspace,
    /// The grad-h solve's buffers.
    gradh: GradHWorkspace,
    /// ρ, N_i, ∇·v, |∇×v|, Ω, G ζ/2.
    dc: DensityColumns,
    mass: Vec<f64>,
    h: Vec<f64>,
    velocity: Vec<Vec3>,
    held_u: Vec<f64>,
    pressure: Vec<f64>,
    sound_speed: Vec<f64>,
    balsara: Vec<f64>,
    acceleration: Vec<Vec3>,
    energy_rate: Vec<f64>,
    signal_speed: Vec<f64>,
    gravity_acceleration: Vec<Vec3>,
    /// Velocities and internal energies predicted to the end of the step (in [`Simulation::advance`]).
    v_pred: Vec<Vec3>,
    /// The point masses' velocities predicted to the end of the step.
    pm_v_pred: Vec<Vec3>,
    u_pred: Vec<f64>,
}

/// Point masses need self-gravity and open boundaries, and valid fields.
fn check_point_masses(physics: &Physics, pm: &PointMasses) -> Result<()> {
    if pm.is_empty() {
        return pm.check_lengths();
    }
    pm.validate()?;
    if physics.gravity.is_none() {
        return Err(Error::InvalidParameter {
            name: "gravity".into(),
            message: format!(
                "{} point masses need self-gravity: add a [gravity] section",
                pm.len()
            ),
        });
    }
    if physics.boundary.is_some() {
        return Err(Error::InvalidParameter {
            name: "box".into(),
            message: "point masses in a periodic box are not supported".into(),
        });
    }
    Ok(())
}

/// Adds the point masses' gravity to the gas accelerations `gas_acceleration` and to `p.potential`,
/// and sets the point masses' accelerations and potentials
/// ([`crate::gravity::point_mass::add_point_mass_gravity`], softened with the kernel of `g`).
fn add_point_mass_gravity_of(
    g: &GravityOptions,
    p: &mut Particles,
    pm: &mut PointMasses,
    gas_acceleration: &mut [Vec3],
) -> Result<()> {
    use crate::gravity::point_mass::{add_point_mass_gravity, GasSources, PointSources};
    pm.check_lengths()?;
    crate::error::check_lengths(
        p.len(),
        &[
            ("potential", p.potential.len()),
            ("gravity acceleration", gas_acceleration.len()),
        ],
    )?;
    let gas = GasSources {
        position: &p.position,
        mass: &p.mass,
        smoothing_length: &p.smoothing_length,
    };
    let src = PointSources {
        position: &pm.position,
        mass: &pm.mass,
        softening: &pm.softening,
    };
    let (acc, pot) = (&mut pm.acceleration, &mut pm.potential);
    let gc = g.gravitational_constant;
    match g.kernel {
        KernelChoice::M4 | KernelChoice::M4Table => add_point_mass_gravity(
            &M4,
            gc,
            gas,
            src,
            gas_acceleration,
            &mut p.potential,
            acc,
            pot,
        ),
        KernelChoice::WendlandC4 => add_point_mass_gravity(
            &WendlandC4,
            gc,
            gas,
            src,
            gas_acceleration,
            &mut p.potential,
            acc,
            pot,
        ),
    }
    const CAUSE: &str = "point-mass gravity overflowed";
    crate::particles::check_finite_vectors(["ax", "ay", "az"], gas_acceleration, CAUSE)?;
    crate::particles::check_finite("phi", &p.potential, CAUSE)?;
    for k in 0..pm.len() {
        let a = pm.acceleration[k];
        if let Some(v) = a
            .into_iter()
            .chain([pm.potential[k]])
            .find(|v| !v.is_finite())
        {
            return Err(Error::InvalidPointMass {
                index: k,
                field: "acceleration",
                value: v,
                reason: CAUSE,
            });
        }
    }
    Ok(())
}

/// The first kick and the drift of the point masses for a step of `dt`, with their velocities
/// predicted to its end in `v_pred` (resized to their number).
pub(crate) fn kick_drift_point_masses(pm: &mut PointMasses, dt: f64, v_pred: &mut Vec<Vec3>) {
    let half = 0.5 * dt;
    v_pred.resize(pm.len(), [0.0; 3]);
    for k in 0..pm.len() {
        for c in 0..3 {
            pm.velocity[k][c] += pm.acceleration[k][c] * half;
            pm.position[k][c] += pm.velocity[k][c] * dt;
            v_pred[k][c] = pm.velocity[k][c] + pm.acceleration[k][c] * half;
        }
    }
}

/// The second kick of the point masses, by `half` the step.
pub(crate) fn kick_point_masses(pm: &mut PointMasses, half: f64) {
    for k in 0..pm.len() {
        for c in 0..3 {
            pm.velocity[k][c] += pm.acceleration[k][c] * half;
        }
    }
}

/// Keeps the entries of `v` where `keep` is true, in their order.
fn retain<T>(v: &mut Vec<T>, keep: &[bool]) {
    let mut i = 0;
    v.retain(|_| {
        let k = keep.get(i).copied().unwrap_or(true);
        i += 1;
        k
    });
}

/// Keeps the particles where `keep` is true, in their order (every column).
fn retain_particles(p: &mut Particles, keep: &[bool]) {
    retain(&mut p.position, keep);
    retain(&mut p.velocity, keep);
    retain(&mut p.acceleration, keep);
    retain(&mut p.mass, keep);
    retain(&mut p.smoothing_length, keep);
    retain(&mut p.density, keep);
    retain(&mut p.internal_energy, keep);
    retain(&mut p.internal_energy_rate, keep);
    retain(&mut p.potential, keep);
    retain(&mut p.mean_molecular_weight, keep);
    retain(&mut p.star, keep);
    retain(&mut p.velocity_divergence, keep);
    retain(&mut p.neighbour_count, keep);
}

/// The error of a step `step` whose rates met an invalid particle: the run diverged there.
pub(crate) fn diverged_at(step: u64) -> impl Fn(Error) -> Error {
    move |e| match e {
        Error::InvalidParticle {
            index,
            field,
            value,
            ..
        } => Error::Diverged {
            step,
            index,
            field,
            value,
        },
        e => e,
    }
}

/// The time step that the rates allow (module docs, step 5): min_i [C h_i / v_sig,i,
/// C_a √(h_i / |a_i|)] over the particles given (Monaghan 1992, §10.3).
pub(crate) fn allowed_step(
    physics: &Physics,
    smoothing_length: &[f64],
    signal_speed: &[f64],
    acceleration: &[Vec3],
) -> f64 {
    let mut dt = f64::INFINITY;
    for ((&h, &v), a) in smoothing_length.iter().zip(signal_speed).zip(acceleration) {
        if v > 0.0 {
            dt = dt.min(physics.courant * h / v);
        }
        let a2 = norm2(a);
        if a2 > 0.0 {
            dt = dt.min(physics.acceleration * (h / a2.sqrt()).sqrt());
        }
    }
    dt
}

/// The first kick and the drift of a step of `dt` (module docs, steps 1–2), with the velocities
/// and energies predicted to its end (`v_pred`, `u_pred`, of the particles' length); positions
/// wrapped into `boundary`; the floored kicks counted and their energy summed in `floors`.
pub(crate) fn kick_drift(
    p: &mut Particles,
    dt: f64,
    boundary: Option<&PeriodicBox>,
    v_pred: &mut [Vec3],
    u_pred: &mut [f64],
    floors: &mut (u64, ExactSum),
) {
    let half = 0.5 * dt;
    for i in 0..p.len() {
        for k in 0..3 {
            p.velocity[i][k] += p.acceleration[i][k] * half;
            p.position[i][k] += p.velocity[i][k] * dt;
            v_pred[i][k] = p.velocity[i][k] + p.acceleration[i][k] * half;
        }
        let du = p.internal_energy_rate[i] * half;
        p.internal_energy[i] = floor_u(
            p.internal_energy[i] + du,
            p.mass[i],
            &mut floors.0,
            &mut floors.1,
        );
        // Not f64::max, which would turn a NaN into 0 and hide it.
        let predicted = p.internal_energy[i] + du;
        u_pred[i] = if predicted < 0.0 { 0.0 } else { predicted };
        if let Some(b) = boundary {
            b.wrap(&mut p.position[i]);
        }
    }
}

/// The second kick of a step (module docs, step 4), by `half` the step.
pub(crate) fn kick(p: &mut Particles, half: f64, floors: &mut (u64, ExactSum)) {
    for i in 0..p.len() {
        for k in 0..3 {
            p.velocity[i][k] += p.acceleration[i][k] * half;
        }
        p.internal_energy[i] = floor_u(
            p.internal_energy[i] + p.internal_energy_rate[i] * half,
            p.mass[i],
            &mut floors.0,
            &mut floors.1,
        );
    }
}

/// The first field of particle `i` that is not finite (position, velocity, u, ρ), with its value.
pub(crate) fn non_finite(p: &Particles, i: usize) -> Option<(&'static str, f64)> {
    let fields: [(&'static str, f64); 8] = [
        ("x", p.position[i][0]),
        ("y", p.position[i][1]),
        ("z", p.position[i][2]),
        ("vx", p.velocity[i][0]),
        ("vy", p.velocity[i][1]),
        ("vz", p.velocity[i][2]),
        ("u", p.internal_energy[i]),
        ("rho", p.density[i]),
    ];
    fields.into_iter().find(|(_, v)| !v.is_finite())
}

fn floor_u(u: f64, mass: f64, floored: &mut u64, created: &mut ExactSum) -> f64 {
    if u < 0.0 {
        *floored += 1;
        created.add(-(mass * u));
        0.0
    } else {
        u
    }
}

/// What a finished run did.
#[derive(Clone, Debug, PartialEq)]
pub struct RunSummary {
    /// Steps taken.
    pub steps: u64,
    /// Snapshots written.
    pub snapshots: usize,
    /// Totals at the start and at the end.
    pub first: Diagnostics,
    /// Totals at the end.
    pub last: Diagnostics,
    /// Times the u ≥ 0 floor was applied.
    pub floored: u64,
    /// Energy the floor created (Σ m |u| of the floored kicks).
    pub floor_energy: f64,
    /// Self-gravitating runs: the periastron passages and mergers of each pair of stars
    /// (`events.csv`; empty with fewer than two stars).
    pub events: Vec<crate::remnants::PairEvents>,
    /// Whether the run stopped before its end because a stop was requested (the state is in the
    /// checkpoint, when checkpoints are written).
    pub stopped: bool,
    /// The step and time of the checkpoint the run resumed from, if it did.
    pub resumed_from: Option<(u64, f64)>,
}

impl RunSummary {
    /// Relative change of the total energy, (E_end − E_start)/|E_start| (absolute change when
    /// E_start = 0).
    pub fn energy_drift(&self) -> f64 {
        let e0 = self.first.total();
        let d = self.last.total() - e0;
        if e0 != 0.0 {
            d / e0.abs()
        } else {
            d
        }
    }
}

/// The StarSmasher snapshot of the current state (header fields t, dt, nit, nnopt, nav, α, β, tf,
/// dtout and nout filled in).
pub fn snapshot(
    sim: &Simulation,
    params: &RunParameters,
    index: usize,
    dt: f64,
) -> Result<crate::io::SphSnapshot> {
    snapshot_of(
        sim.particles.clone(),
        &sim.physics,
        sim.step,
        sim.time,
        params,
        index,
        dt,
    )
}

/// The snapshot of `particles` at step `step` and time `time` (see [`snapshot`]).
pub(crate) fn snapshot_of(
    particles: Particles,
    physics: &Physics,
    step: u64,
    time: f64,
    params: &RunParameters,
    index: usize,
    dt: f64,
) -> Result<crate::io::SphSnapshot> {
    let nnopt = i32::try_from(params.sph.neighbours).map_err(|_| Error::InvalidParameter {
        name: "sph.neighbours".into(),
        message: "too large for the snapshot header".into(),
    })?;
    let mut header = crate::io::SphHeader {
        nnopt,
        tf: params.run.end_time,
        dtout: params.run.output_interval,
        nout: i32::try_from(index).unwrap_or(i32::MAX),
        nit: i32::try_from(step).unwrap_or(i32::MAX),
        t: time,
        dt,
        ..Default::default()
    };
    let (alpha, beta) = physics.viscosity.coefficients();
    header.alpha = alpha;
    header.beta = beta;
    Ok(crate::io::SphSnapshot {
        header,
        particles,
        cooling: None,
    })
}

/// The name of snapshot `index`: `out0000.sph` … (`%04d`, `%05d` past 9999, as StarSmasher).
pub fn snapshot_name(index: usize) -> String {
    format!("out{index:04}.sph")
}

/// The name of snapshot `index` in `format`: `out0000.sph` … as [`snapshot_name`], or
/// `out0000.hdf5` … for [`SnapshotFormat::Hdf5`](crate::params::SnapshotFormat::Hdf5).
pub fn snapshot_file_name(index: usize, format: crate::params::SnapshotFormat) -> String {
    format!("out{index:04}.{}", format.extension())
}

/// Writes `snap` to `path` in `format` ([`crate::io::sph::write`], or the HDF5 writer of the
/// feature `hdf5`).
///
/// # Errors
/// Those of the writer; without the feature `hdf5`, [`Error::InvalidParameter`] naming
/// `output.format` for [`SnapshotFormat::Hdf5`](crate::params::SnapshotFormat::Hdf5).
pub fn write_snapshot(
    path: &std::path::Path,
    snap: &crate::io::SphSnapshot,
    format: crate::params::SnapshotFormat,
) -> Result<()> {
    use crate::params::SnapshotFormat;
    match format {
        SnapshotFormat::Sph => crate::io::sph::write(path, snap),
        #[cfg(feature = "hdf5")]
        SnapshotFormat::Hdf5 => crate::io::hdf5::write(path, snap),
        #[cfg(not(feature = "hdf5"))]
        SnapshotFormat::Hdf5 => Err(Error::InvalidParameter {
            name: "output.format".into(),
            message: "\"hdf5\" needs a starsph built with the feature hdf5".into(),
        }),
    }
}

/// [`write_snapshot`] with the point masses `pm` ([`crate::io::sph::write_with_point_masses`]:
/// after the gas, and a gas u of exactly 0 lifted to the smallest positive normal f64; or the
/// HDF5 writer's `PartType5`), as a run writes its snapshots.
///
/// # Errors
/// Those of [`write_snapshot`].
pub fn write_snapshot_with_point_masses(
    path: &std::path::Path,
    snap: &crate::io::SphSnapshot,
    pm: &PointMasses,
    format: crate::params::SnapshotFormat,
) -> Result<()> {
    use crate::params::SnapshotFormat;
    match format {
        SnapshotFormat::Sph => crate::io::sph::write_with_point_masses(path, snap, pm),
        #[cfg(feature = "hdf5")]
        SnapshotFormat::Hdf5 => crate::io::hdf5::write_with_point_masses(path, snap, pm),
        #[cfg(not(feature = "hdf5"))]
        SnapshotFormat::Hdf5 => Err(Error::InvalidParameter {
            name: "output.format".into(),
            message: "\"hdf5\" needs a starsph built with the feature hdf5".into(),
        }),
    }
}

/// Header of `energy.csv`.
pub const ENERGY_HEADER: &str = "step,t,dt,ekin,eint,epot,etot,px,py,pz,lx,ly,lz";

/// The column that `energy.csv` gains at its end in a run with point masses: the energy accretion
/// has taken out so far (`Simulation::accreted_energy`; etot + eacc is what the integrator
/// conserves).
pub const ACCRETED_ENERGY_COLUMN: &str = "eacc";

fn energy_row(step: u64, dt: f64, d: &Diagnostics) -> String {
    use crate::io::text::format_g17 as g;
    let values = [
        d.time,
        dt,
        d.kinetic,
        d.internal,
        d.potential,
        d.total(),
        d.momentum[0],
        d.momentum[1],
        d.momentum[2],
        d.angular_momentum[0],
        d.angular_momentum[1],
        d.angular_momentum[2],
    ];
    let mut row = step.to_string();
    for v in values {
        row.push(',');
        row.push_str(&g(v));
    }
    row
}

/// What [`run`] does with the outputs of an earlier run (snapshots `out<digits>.sph`,
/// `energy.csv`, `bound.csv`, `remnants.csv`, `events.csv`, `checkpoint.bin`) found in its output
/// folder.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ExistingOutputs {
    /// Refuse the run ([`Error::OutputFolderInUse`]) and leave the folder as it is.
    #[default]
    Refuse,
    /// Remove those files (and nothing else in the folder) before the first output.
    Overwrite,
}

/// Whether [`run`] resumes from the checkpoint of its output folder
/// (`checkpoint.bin`, [`crate::checkpoint`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Resume {
    /// Resume when the folder holds a checkpoint (of a run with the same parameters, else the
    /// run is refused); start afresh otherwise. With [`ExistingOutputs::Overwrite`] a checkpoint
    /// is removed with the other outputs and the run starts afresh.
    #[default]
    Auto,
    /// Resume from the folder's checkpoint, which must exist (`starsph run --resume`).
    Required,
}

/// How [`run`] treats its output folder.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct RunOptions {
    /// What to do with the outputs of an earlier run in the folder.
    pub existing: ExistingOutputs,
    /// Whether to resume from the folder's checkpoint.
    pub resume: Resume,
    /// Files the run reads that `params` does not name (the parameter file itself): none of the
    /// run's outputs may be one of them.
    pub inputs: Vec<std::path::PathBuf>,
}

/// The fixed names of a run's outputs besides its snapshots.
const RUN_TABLES: [&str; 5] = [
    "energy.csv",
    "bound.csv",
    "remnants.csv",
    "events.csv",
    crate::checkpoint::CHECKPOINT_NAME,
];

/// Whether a file called `name` is an output of a run: a snapshot `out<digits>.sph` or
/// `out<digits>.hdf5` (as [`snapshot_file_name`] makes them), one of its tables or its checkpoint.
pub fn is_run_output(name: &str) -> bool {
    snapshot_index(name).is_some() || RUN_TABLES.contains(&name)
}

/// The digits of a snapshot name `out<digits>.sph` or `out<digits>.hdf5` (at least four).
fn snapshot_index(name: &str) -> Option<&str> {
    name.strip_prefix("out")
        .and_then(|s| s.strip_suffix(".sph").or_else(|| s.strip_suffix(".hdf5")))
        .filter(|d| d.len() >= 4 && d.bytes().all(|b| b.is_ascii_digit()))
}

/// The files that the `[initial]` section of `params` reads (the particle file of
/// `kind = "file"`, the profile files of stars), relative paths taken from `base`.
fn run_inputs(params: &RunParameters, base: &std::path::Path) -> Vec<std::path::PathBuf> {
    use crate::setup::InitialConditions;
    match &params.initial {
        InitialConditions::File(f) => vec![f.full_path(base)],
        InitialConditions::Star(star) => star.profile_path(base).into_iter().collect(),
        InitialConditions::Collision(c) => c
            .star
            .profile_path(base)
            .into_iter()
            .chain(c.star2.as_ref().and_then(|s| s.profile_path(base)))
            .collect(),
        InitialConditions::Binary(b) => b
            .star
            .profile_path(base)
            .into_iter()
            .chain(b.star2.as_ref().and_then(|s| s.profile_path(base)))
            .collect(),
        InitialConditions::Disruption(d) => d.star.profile_path(base).into_iter().collect(),
        _ => Vec::new(),
    }
}

/// Checks the output folder of a run before anything is read or written, and returns the
/// outputs of an earlier run in it (sorted).
///
/// # Errors
/// [`Error::OutputIsInput`] when one of `inputs` is, or would be, an output of the run (an input
/// in `out_dir` under an output's name, or an output there that is a link to an input);
/// [`Error::Io`] when the folder cannot be listed or is a file.
fn earlier_outputs(
    out_dir: &std::path::Path,
    inputs: &[std::path::PathBuf],
) -> Result<Vec<std::path::PathBuf>> {
    let input_refs: Vec<&std::path::Path> =
        inputs.iter().map(std::path::PathBuf::as_path).collect();
    // An input that the run would write over by name, whether or not that output exists yet.
    if let Ok(dir) = std::fs::canonicalize(out_dir) {
        for input in inputs {
            let Ok(full) = std::fs::canonicalize(input) else {
                continue;
            };
            let name = full.file_name().and_then(|n| n.to_str()).unwrap_or("");
            if full.parent() == Some(dir.as_path()) && is_run_output(name) {
                return Err(Error::OutputIsInput {
                    output: out_dir.join(name),
                    input: input.clone(),
                });
            }
        }
    }
    let entries = match std::fs::read_dir(out_dir) {
        Ok(entries) => entries,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(Error::io(out_dir, e)),
    };
    let mut earlier = Vec::new();
    for entry in entries {
        let entry = entry.map_err(|e| Error::io(out_dir, e))?;
        let name = entry.file_name();
        if name.to_str().is_some_and(is_run_output) {
            let path = out_dir.join(&name);
            crate::io::check_not_input(&path, &input_refs)?;
            earlier.push(path);
        }
    }
    earlier.sort();
    Ok(earlier)
}

/// [`Error::OutputFolderInUse`] naming a few of `earlier` (the outputs of an earlier run in
/// `out_dir`), or nothing when there are none.
fn refuse_earlier(out_dir: &std::path::Path, earlier: &[std::path::PathBuf]) -> Result<()> {
    if earlier.is_empty() {
        return Ok(());
    }
    let names: Vec<String> = earlier
        .iter()
        .take(4)
        .filter_map(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
        .collect();
    let found = match earlier.len() {
        n if n > names.len() => format!("{}, … {n} files", names.join(", ")),
        _ => names.join(", "),
    };
    Err(Error::OutputFolderInUse {
        folder: out_dir.to_path_buf(),
        found,
    })
}

/// Runs `params` to its end time, writing `out0000.sph`, `out0001.sph`, … at each output interval,
/// `energy.csv` (a row per step) and, with self-gravity, `bound.csv` (a row per snapshot: t, the
/// mass bound to each remnant, the ejected mass), `remnants.csv` (a row per snapshot: each
/// remnant's bound mass, core centre and size, spin; the core separations and merger flags) and
/// `events.csv` (periastron passages, mergers), all from [`crate::remnants::RemnantFiles`], into
/// `out_dir`. `base` is the parameter file's folder.
/// `progress` is called after every step. Everything that can be checked before the first output
/// (parameters, initial particles, the initial rates) is checked before anything is written.
///
/// `options` says what happens to the outputs of an earlier run found in `out_dir` (by default
/// the run is refused: [`Error::OutputFolderInUse`]) and names the inputs beyond those in
/// `params` (the parameter file). No input, including the `[initial]` file and star profiles,
/// may be one of the run's outputs ([`Error::OutputIsInput`]). Both checks come before anything
/// is read or written; outputs of an earlier run are removed (with
/// [`ExistingOutputs::Overwrite`]) only after the initial particles are built and checked.
///
/// Checkpoints: see [`run_controlled`], of which this is the run that is never asked to stop.
pub fn run(
    params: &RunParameters,
    base: &std::path::Path,
    out_dir: &std::path::Path,
    options: &RunOptions,
    progress: impl FnMut(f64, u64),
) -> Result<RunSummary> {
    run_controlled(params, base, out_dir, options, || false, progress)
}

/// [`run`] with checkpoints and a way to stop it.
///
/// **Checkpoints** (`checkpoint.bin` in `out_dir`, [`crate::checkpoint`]) are written every
/// `run.checkpoint_interval` wall-clock seconds (after the step during which the interval
/// ended), when `stop` returns true (checked between steps: the run then writes a checkpoint
/// and returns with [`RunSummary::stopped`] set), and at the end of a run that wrote or resumed
/// from one (so that the folder's checkpoint is never older than its outputs). With
/// `run.checkpoint_interval = 0` none is written, and a stop returns without one.
///
/// **Resuming**: when `out_dir` holds a checkpoint and `options.existing` is
/// [`ExistingOutputs::Refuse`] (or `options.resume` is [`Resume::Required`]), the run continues
/// from it instead of starting afresh, provided that it was made with the same parameters
/// (`run.checkpoint_interval` aside); the tables are cut back to their lengths at the
/// checkpoint, `events.csv` is restored and the snapshots after it removed, so that the outputs
/// of the resumed run are byte-identical to those of a run that was not interrupted.
///
/// # Errors
/// Those of [`run`]; [`Error::CheckpointMismatch`] when the folder's checkpoint was made with
/// other parameters; [`Error::File`] (naming the file) for a checkpoint that is missing with
/// [`Resume::Required`], truncated or corrupt, and for a table shorter than at the checkpoint;
/// [`Error::InvalidParameter`] naming `resume` for [`Resume::Required`] with
/// [`ExistingOutputs::Overwrite`].
pub fn run_controlled(
    params: &RunParameters,
    base: &std::path::Path,
    out_dir: &std::path::Path,
    options: &RunOptions,
    stop: impl Fn() -> bool,
    progress: impl FnMut(f64, u64),
) -> Result<RunSummary> {
    let start = start_outputs(params, base, out_dir, options)?;
    let physics = Physics::from_params(params)?;
    if let Some(c) = start.resume {
        let mut sim = Simulation::restore(physics, &c)?;
        let state = LoopState::of(&c);
        drop(c);
        let control = LoopControl {
            stop: &stop,
            checkpoint: start.plan,
            resume: Some(state),
        };
        return run_loop(&mut sim, true, params, out_dir, &[], control, progress);
    }
    let (particles, point_masses) = initial_state(params, base)?;
    let mut sim = Simulation::with_point_masses(physics, particles, point_masses)?;
    let control = LoopControl {
        stop: &stop,
        checkpoint: start.plan,
        resume: None,
    };
    run_loop(
        &mut sim,
        true,
        params,
        out_dir,
        &start.earlier,
        control,
        progress,
    )
}

/// The initial gas particles and point masses of `params` ([`crate::setup::initial_particles`]):
/// with `[initial] kind = "file"` and a StarSmasher snapshot, its records with u = 0 are point
/// masses ([`crate::io::sph::split_point_masses`]); the point masses of `[[point_masses]]` follow
/// those of the file. `base` is the parameter file's folder.
///
/// # Errors
/// Those of [`crate::setup::initial_particles`] and of the reader.
pub fn initial_state(
    params: &RunParameters,
    base: &std::path::Path,
) -> Result<(Particles, PointMasses)> {
    use crate::setup::InitialConditions;
    let (particles, mut point_masses) = match &params.initial {
        InitialConditions::File(f)
            if crate::io::Format::from_path(&f.full_path(base)) == crate::io::Format::Sph =>
        {
            let full = f.full_path(base);
            crate::setup::check_budget(params, &crate::budget::MemoryBudget::process()?)?;
            let (snap, pm) = crate::io::sph::read_with_point_masses(&full)?;
            let input = crate::io::Input {
                particles: snap.particles,
                has_h: true,
                sph: Some((snap.header, snap.cooling)),
                lines: None,
                hdf5: false,
            };
            input
                .particles
                .validate_for_run()
                .map_err(|e| input.in_file(&full, e))?;
            pm.validate().map_err(|e| Error::InFile {
                path: full.clone(),
                place: "a point mass (a record with u = 0)".into(),
                error: Box::new(e),
            })?;
            (input.particles, pm)
        }
        // The set-ups' own point masses (a softened core, a disruption's point mass).
        _ => crate::setup::initial_state(params, base)?,
    };
    point_masses.append(params.point_masses());
    Ok((particles, point_masses))
}

/// How a run starts on its output folder ([`start_outputs`]).
pub(crate) struct Start {
    /// The outputs of an earlier run, to remove once the run starts afresh.
    pub(crate) earlier: Vec<std::path::PathBuf>,
    /// The checkpoints to write.
    pub(crate) plan: Option<CheckpointPlan>,
    /// The checkpoint to resume from.
    pub(crate) resume: Option<crate::checkpoint::Checkpoint<'static>>,
}

/// The checks of the output folder before a run (serial or on ranks, where rank 0 makes them):
/// the outputs of an earlier run it holds, the checkpoint plan, and the checkpoint to resume
/// from, read and checked against `params` and the tables of the folder (see
/// [`run_controlled`]). With [`ExistingOutputs::Refuse`] and nothing to resume, the outputs of
/// an earlier run are [`Error::OutputFolderInUse`].
pub(crate) fn start_outputs(
    params: &RunParameters,
    base: &std::path::Path,
    out_dir: &std::path::Path,
    options: &RunOptions,
) -> Result<Start> {
    let mut inputs = run_inputs(params, base);
    inputs.extend(options.inputs.iter().cloned());
    let earlier = earlier_outputs(out_dir, &inputs)?;
    let plan = CheckpointPlan::of(params, out_dir);
    let path = out_dir.join(crate::checkpoint::CHECKPOINT_NAME);
    let resume = match (options.resume, options.existing) {
        (Resume::Required, ExistingOutputs::Overwrite) => {
            return Err(Error::InvalidParameter {
                name: "resume".into(),
                message: "a run cannot both resume from its checkpoint and overwrite it".into(),
            })
        }
        (Resume::Required, _) => true,
        (Resume::Auto, ExistingOutputs::Refuse) => path.exists(),
        (Resume::Auto, ExistingOutputs::Overwrite) => false,
    };
    if !resume {
        if options.existing == ExistingOutputs::Refuse {
            refuse_earlier(out_dir, &earlier)?;
        }
        return Ok(Start {
            earlier,
            plan,
            resume: None,
        });
    }
    if options.resume == Resume::Required && !path.exists() {
        return Err(Error::File {
            path,
            message: "no checkpoint to resume from (one is written every \
                      run.checkpoint_interval seconds, on SIGTERM and SIGINT, and at the end \
                      of a run that wrote one)"
                .into(),
        });
    }
    let c = crate::checkpoint::read(&path)?;
    let now = crate::checkpoint::canonical_parameters(params);
    if let Some(difference) = crate::checkpoint::first_difference(&c.parameters, &now) {
        return Err(Error::CheckpointMismatch { path, difference });
    }
    // Every table at least as long as at the checkpoint, before anything is cut.
    for (name, length) in &c.tables {
        let table = out_dir.join(name);
        let found = std::fs::metadata(&table)
            .map_err(|e| Error::io(&table, e))?
            .len();
        if found < *length {
            return Err(Error::File {
                path: table,
                message: format!(
                    "holds {found} bytes, fewer than the {length} it held at the checkpoint \
                     {}: it is not the table of the run the checkpoint belongs to (start \
                     the run again with `starsph run --overwrite`)",
                    path.display()
                ),
            });
        }
    }
    Ok(Start {
        earlier: Vec::new(),
        plan,
        resume: Some(c),
    })
}

/// What the time loop writes checkpoints with: where, how often (wall-clock seconds) and the
/// run's canonical parameters.
pub(crate) struct CheckpointPlan {
    path: std::path::PathBuf,
    interval: f64,
    parameters: String,
}

impl CheckpointPlan {
    /// The checkpoints of a run of `params` into `out_dir` (`None` with
    /// `run.checkpoint_interval = 0`); the same on every rank.
    pub(crate) fn of(params: &RunParameters, out_dir: &std::path::Path) -> Option<CheckpointPlan> {
        let interval = params.run.checkpoint_interval;
        (interval > 0.0).then(|| CheckpointPlan {
            path: out_dir.join(crate::checkpoint::CHECKPOINT_NAME),
            interval,
            parameters: crate::checkpoint::canonical_parameters(params),
        })
    }
}

/// What the time loop carries between steps besides the simulation: the snapshot counter, the
/// next output time, the first totals, the lengths of the tables and the remnant tracker.
pub(crate) struct LoopState {
    snapshots: usize,
    next_output: f64,
    first: Diagnostics,
    step: u64,
    time: f64,
    tables: Vec<(String, u64)>,
    events: Option<String>,
    /// Whether the run tracks remnants (on every rank; the tracker itself is the writer's).
    tracked: bool,
    tracker: Option<crate::remnants::RemnantTracker>,
}

impl LoopState {
    pub(crate) fn of(c: &crate::checkpoint::Checkpoint<'_>) -> LoopState {
        let f = &c.first;
        LoopState {
            snapshots: usize::try_from(c.snapshots).unwrap_or(usize::MAX),
            next_output: c.next_output,
            first: Diagnostics {
                time: f[0],
                kinetic: f[1],
                internal: f[2],
                potential: f[3],
                momentum: [f[4], f[5], f[6]],
                angular_momentum: [f[7], f[8], f[9]],
            },
            step: c.step,
            time: c.time,
            tables: c.tables.clone(),
            events: c.events.clone(),
            tracked: c.tracker.is_some(),
            tracker: c.tracker.as_ref().map(|t| t.clone().into_owned()),
        }
    }

    /// What the ranks other than the writer need of the state (the counters, the first totals,
    /// whether remnants are tracked), as words to send.
    pub(crate) fn to_words(&self) -> Vec<u64> {
        let f = &self.first;
        let mut w = vec![
            self.snapshots as u64,
            self.next_output.to_bits(),
            self.step,
            self.time.to_bits(),
            u64::from(self.tracked),
        ];
        w.extend(
            [
                f.time,
                f.kinetic,
                f.internal,
                f.potential,
                f.momentum[0],
                f.momentum[1],
                f.momentum[2],
                f.angular_momentum[0],
                f.angular_momentum[1],
                f.angular_momentum[2],
            ]
            .map(f64::to_bits),
        );
        w
    }

    /// The state of [`to_words`](Self::to_words) on a rank that writes nothing: no tables,
    /// events or tracker.
    ///
    /// # Errors
    /// [`Error::Communication`] for words of another length.
    pub(crate) fn from_words(w: &[u64]) -> Result<LoopState> {
        if w.len() != 15 {
            return Err(Error::Communication {
                message: format!("the resumed loop's state: {} words for 15", w.len()),
            });
        }
        let f = |k: usize| f64::from_bits(w[k]);
        Ok(LoopState {
            snapshots: usize::try_from(w[0]).unwrap_or(usize::MAX),
            next_output: f(1),
            first: Diagnostics {
                time: f(5),
                kinetic: f(6),
                internal: f(7),
                potential: f(8),
                momentum: [f(9), f(10), f(11)],
                angular_momentum: [f(12), f(13), f(14)],
            },
            step: w[2],
            time: f(3),
            tables: Vec::new(),
            events: None,
            tracked: w[4] != 0,
            tracker: None,
        })
    }

    /// The length of table `name` at the checkpoint.
    fn table(&self, name: &str, path: &std::path::Path) -> Result<u64> {
        self.tables
            .iter()
            .find(|(n, _)| n == name)
            .map(|&(_, l)| l)
            .ok_or_else(|| Error::File {
                path: path.to_path_buf(),
                message: format!("the checkpoint records no length of {name}"),
            })
    }
}

/// How the time loop is driven beyond the parameters: a request to stop (checked between
/// steps), the checkpoints to write and the state to resume from (on the ranks of a distributed
/// run, the same on every rank; the writer holds the tables and the remnant tracker).
pub(crate) struct LoopControl<'a> {
    pub(crate) stop: &'a dyn Fn() -> bool,
    pub(crate) checkpoint: Option<CheckpointPlan>,
    pub(crate) resume: Option<LoopState>,
}

/// A run's state as the time loop drives it: the whole set in one process ([`Simulation`]) or
/// one rank's part of it
/// ([`RankSimulation`](crate::distributed_run::RankSimulation)). The methods that take `&mut
/// self` are collective over the ranks.
pub(crate) trait Evolution {
    /// Time.
    fn time(&self) -> f64;
    /// Steps taken.
    fn steps(&self) -> u64;
    /// The physics.
    fn physics(&self) -> &Physics;
    /// The step the rates allow.
    fn allowed_dt(&mut self) -> Result<f64>;
    /// One step.
    fn advance(&mut self, dt: f64) -> Result<()>;
    /// Totals of the state.
    fn totals(&mut self) -> Result<Diagnostics>;
    /// Kicks floored and the energy they created.
    fn floors(&mut self) -> Result<(u64, f64)>;
    /// On the writer, the state, of which at least the particles `members` (sorted original
    /// indices; all with `None`) are current; `None` elsewhere.
    fn writer_state(
        &mut self,
        members: Option<&[u32]>,
    ) -> Result<Option<std::borrow::Cow<'_, Particles>>>;
    /// The writer's `members` on every rank.
    fn share_members(&mut self, members: Vec<u32>) -> Result<Vec<u32>>;
    /// For each flag, whether it is set on any rank (the same answer on every rank): a stop
    /// asked of one process, or a checkpoint due by one rank's clock, is then taken by all at
    /// the same step.
    fn any_rank(&mut self, flags: [bool; 2]) -> Result<[bool; 2]> {
        Ok(flags)
    }
    /// On the writer, what a checkpoint holds of the state (the whole set, in original order);
    /// `None` elsewhere.
    fn checkpoint_state(&mut self) -> Result<Option<RunState<'_>>>;
    /// The gas particles absorbed by point masses in the last step (indices before it,
    /// ascending).
    fn absorbed(&self) -> &[usize] {
        &[]
    }
    /// The point masses of the state (on the writer), `None` where there are none.
    fn point_masses(&self) -> Option<&PointMasses> {
        None
    }
    /// The energy accretion has taken out so far.
    fn accreted_energy(&self) -> f64 {
        0.0
    }
}

/// What a checkpoint holds of a run's state besides the time loop's own counters: the particles
/// and the per-particle values of the last rate evaluation that the next step reads, and the
/// floor's counters.
pub(crate) struct RunState<'a> {
    pub(crate) step: u64,
    pub(crate) time: f64,
    pub(crate) floored: u64,
    pub(crate) floor_sum: ExactSum,
    pub(crate) particles: std::borrow::Cow<'a, Particles>,
    pub(crate) signal_speed: std::borrow::Cow<'a, [f64]>,
    pub(crate) pressure: std::borrow::Cow<'a, [f64]>,
    pub(crate) entropy: std::borrow::Cow<'a, [f64]>,
    pub(crate) point_masses: std::borrow::Cow<'a, PointMasses>,
    pub(crate) accreted_sum: ExactSum,
}

impl Evolution for Simulation {
    fn time(&self) -> f64 {
        self.time
    }
    fn steps(&self) -> u64 {
        self.step
    }
    fn physics(&self) -> &Physics {
        &self.physics
    }
    fn allowed_dt(&mut self) -> Result<f64> {
        Ok(Simulation::allowed_dt(self))
    }
    fn advance(&mut self, dt: f64) -> Result<()> {
        Simulation::advance(self, dt)
    }
    fn totals(&mut self) -> Result<Diagnostics> {
        Ok(self.diagnostics())
    }
    fn floors(&mut self) -> Result<(u64, f64)> {
        Ok((self.floored, self.floor_energy))
    }
    fn writer_state(
        &mut self,
        _members: Option<&[u32]>,
    ) -> Result<Option<std::borrow::Cow<'_, Particles>>> {
        Ok(Some(std::borrow::Cow::Borrowed(&self.particles)))
    }
    fn share_members(&mut self, members: Vec<u32>) -> Result<Vec<u32>> {
        Ok(members)
    }
    fn checkpoint_state(&mut self) -> Result<Option<RunState<'_>>> {
        use std::borrow::Cow;
        Ok(Some(RunState {
            step: self.step,
            time: self.time,
            floored: self.floored,
            floor_sum: self.floor_sum.clone(),
            particles: Cow::Borrowed(&self.particles),
            signal_speed: Cow::Borrowed(&self.signal_speed),
            pressure: Cow::Borrowed(&self.pressure),
            entropy: Cow::Borrowed(&self.entropy),
            point_masses: Cow::Borrowed(&self.point_masses),
            accreted_sum: self.accreted_sum.clone(),
        }))
    }
    fn absorbed(&self) -> &[usize] {
        &self.absorbed
    }
    fn point_masses(&self) -> Option<&PointMasses> {
        Some(&self.point_masses).filter(|pm| !pm.is_empty())
    }
    fn accreted_energy(&self) -> f64 {
        self.accreted_energy
    }
}

/// The time loop of [`run`] on `sim` (files written where `writer`): snapshots, `energy.csv`,
/// and with self-gravity the remnant tables; checkpoints, a stop and the resumption of an
/// interrupted run as `control` says ([`run_controlled`]).
pub(crate) fn run_loop<S: Evolution>(
    sim: &mut S,
    writer: bool,
    params: &RunParameters,
    out_dir: &std::path::Path,
    earlier: &[std::path::PathBuf],
    control: LoopControl<'_>,
    mut progress: impl FnMut(f64, u64),
) -> Result<RunSummary> {
    use std::io::Write;
    let LoopControl {
        stop,
        checkpoint: plan,
        resume,
    } = control;
    let energy_path = out_dir.join("energy.csv");
    let mut energy = None;
    if writer {
        std::fs::create_dir_all(out_dir).map_err(|e| Error::io(out_dir, e))?;
        for path in earlier {
            std::fs::remove_file(path).map_err(|e| Error::io(path, e))?;
        }
        let file = match &resume {
            None => std::fs::File::options()
                .write(true)
                .create_new(true)
                .open(&energy_path)
                .map_err(|e| Error::io(&energy_path, e))?,
            Some(state) => crate::remnants::reopen_table(
                &energy_path,
                state.table("energy.csv", &energy_path)?,
            )?,
        };
        energy = Some(std::io::BufWriter::new(file));
    }
    // Runs with point masses: energy.csv ends with the accreted energy.
    let with_point_masses = sim.point_masses().is_some();
    let energy_line = |step: u64, dt: f64, d: &Diagnostics, sim: &S| {
        let mut row = energy_row(step, dt, d);
        if with_point_masses {
            row.push(',');
            row.push_str(&crate::io::text::format_g17(sim.accreted_energy()));
        }
        row
    };
    let mut energy_length = match &resume {
        Some(state) if writer => state.table("energy.csv", &energy_path)?,
        _ => 0,
    };
    // A row of energy.csv; its length in bytes.
    let mut write_row = |line: String| -> Result<u64> {
        match energy.as_mut() {
            Some(w) => {
                writeln!(w, "{line}")
                    .and_then(|_| w.flush())
                    .map_err(|e| Error::io(&energy_path, e))?;
                Ok(line.len() as u64 + 1)
            }
            None => Ok(0),
        }
    };
    let write_snap = |sim: &mut S, index: usize, dt: f64| -> Result<Option<Particles>> {
        let (step, time) = (sim.steps(), sim.time());
        let Some(p) = sim.writer_state(None)? else {
            return Ok(None);
        };
        let p = p.into_owned();
        let snap = snapshot_of(p, sim.physics(), step, time, params, index, dt)?;
        let format = params.output.format;
        let none = PointMasses::new();
        write_snapshot_with_point_masses(
            &out_dir.join(snapshot_file_name(index, format)),
            &snap,
            sim.point_masses().unwrap_or(&none),
            format,
        )?;
        Ok(Some(snap.particles))
    };
    // Self-gravitating runs: bound.csv and remnants.csv (a row per snapshot) and events.csv, from
    // the cores picked in the first state (remnants::RemnantFiles).
    let gravity = sim
        .physics()
        .gravity
        .as_ref()
        .map(|g| g.gravitational_constant);
    let end = params.run.end_time;
    let interval = params.run.output_interval;
    let tol = output_tolerance(end, interval);
    let resumed_from = resume.as_ref().map(|s| (s.step, s.time));
    let (first, mut snapshots, mut next_output, mut remnants) = match resume {
        None => {
            let header = if with_point_masses {
                format!("{ENERGY_HEADER},{ACCRETED_ENERGY_COLUMN}")
            } else {
                ENERGY_HEADER.to_string()
            };
            energy_length += write_row(header)?;
            let first = sim.totals()?;
            energy_length += write_row(energy_line(0, 0.0, &first, sim))?;
            let state = write_snap(sim, 0, 0.0)?;
            let mut remnants = match (gravity, &state) {
                (Some(g), Some(p)) => Some(crate::remnants::RemnantFiles::create(out_dir, p, g)?),
                _ => None,
            };
            if let (Some(r), Some(p)) = (remnants.as_mut(), &state) {
                let none = PointMasses::new();
                r.snapshot_with_point_masses(p, sim.point_masses().unwrap_or(&none), sim.time())?;
            }
            (first, 1usize, interval.min(end), remnants)
        }
        Some(state) => {
            if state.tracked != gravity.is_some() {
                return Err(Error::File {
                    path: out_dir.join(crate::checkpoint::CHECKPOINT_NAME),
                    message: format!(
                        "the checkpoint {} a remnant tracker, but the run {} self-gravitating",
                        if state.tracked { "holds" } else { "lacks" },
                        if gravity.is_some() { "is" } else { "is not" }
                    ),
                });
            }
            if writer {
                remove_snapshots_from(out_dir, state.snapshots)?;
            }
            let lengths = match state.tracker {
                Some(_) if writer => (
                    state.table("bound.csv", &out_dir.join("bound.csv"))?,
                    state.table("remnants.csv", &out_dir.join("remnants.csv"))?,
                ),
                _ => (0, 0),
            };
            let remnants = match (state.tracker, writer) {
                (Some(tracker), true) => Some(crate::remnants::RemnantFiles::resume(
                    out_dir,
                    tracker,
                    lengths.0,
                    lengths.1,
                    state.events.unwrap_or_default(),
                )?),
                _ => None,
            };
            (state.first, state.snapshots, state.next_output, remnants)
        }
    };
    let members = remnants
        .as_ref()
        .map(|r| {
            let mut m: Vec<u32> = r
                .tracker()
                .core_members()
                .iter()
                .flat_map(|c| c.iter().map(|&i| i as u32))
                .collect();
            m.sort_unstable();
            m.dedup();
            m
        })
        .unwrap_or_default();
    let members = if gravity.is_some() {
        sim.share_members(members)?
    } else {
        members
    };
    // Checkpoints: every rank takes the same decisions (`Evolution::any_rank`); the writer
    // writes them.
    let mut written = 0u64;
    let mut last_checkpoint = std::time::Instant::now();
    // Save::Due: when the interval has passed; Save::Now: at once (a stop); Save::End: at the
    // end of a run that wrote or resumed from a checkpoint.
    #[derive(PartialEq)]
    enum Save {
        Due,
        Now,
        End,
    }
    let mut save = |when: Save,
                    sim: &mut S,
                    snapshots: usize,
                    next_output: f64,
                    energy_length: u64,
                    remnants: Option<&crate::remnants::RemnantFiles>|
     -> Result<()> {
        let Some(plan) = plan.as_ref() else {
            return Ok(());
        };
        let go = match when {
            Save::Due => {
                let due = writer && last_checkpoint.elapsed().as_secs_f64() >= plan.interval;
                sim.any_rank([due, false])?[0]
            }
            Save::Now => true,
            Save::End => written > 0 || resumed_from.is_some(),
        };
        if !go {
            return Ok(());
        }
        written += 1;
        last_checkpoint = std::time::Instant::now();
        let Some(serial) = sim.checkpoint_state()? else {
            return Ok(());
        };
        let mut tables = vec![("energy.csv".to_string(), energy_length)];
        let (mut events, mut tracker) = (None, None);
        if let Some(r) = remnants {
            let (bound, table, text) = r.written();
            tables.push(("bound.csv".into(), bound));
            tables.push(("remnants.csv".into(), table));
            events = Some(text.to_string());
            tracker = Some(std::borrow::Cow::Borrowed(r.tracker()));
        }
        let f = &first;
        let c = crate::checkpoint::Checkpoint {
            parameters: std::borrow::Cow::Borrowed(&plan.parameters),
            step: serial.step,
            time: serial.time,
            snapshots: snapshots as u64,
            next_output,
            first: [
                f.time,
                f.kinetic,
                f.internal,
                f.potential,
                f.momentum[0],
                f.momentum[1],
                f.momentum[2],
                f.angular_momentum[0],
                f.angular_momentum[1],
                f.angular_momentum[2],
            ],
            floored: serial.floored,
            floor_sum: serial.floor_sum,
            particles: serial.particles,
            signal_speed: serial.signal_speed,
            pressure: serial.pressure,
            entropy: serial.entropy,
            tables,
            events,
            tracker,
            point_masses: serial.point_masses,
            accreted_sum: serial.accreted_sum,
        };
        crate::checkpoint::write(&plan.path, &c)?;
        // The clock of the interval starts again once the file is written.
        last_checkpoint = std::time::Instant::now();
        Ok(())
    };
    let mut stopped = false;
    while sim.time() < end - tol {
        if sim.any_rank([stop(), false])?[0] {
            save(
                Save::Now,
                sim,
                snapshots,
                next_output,
                energy_length,
                remnants.as_ref(),
            )?;
            stopped = true;
            break;
        }
        if sim.steps() >= params.run.max_steps {
            return Err(Error::InvalidParameter {
                name: "run.max_steps".into(),
                message: format!(
                    "{} steps taken and t = {} < end_time = {end}",
                    sim.steps(),
                    sim.time()
                ),
            });
        }
        let dt = step_towards_output(sim.allowed_dt()?, next_output - sim.time(), tol);
        sim.advance(dt)?;
        if let Some(r) = remnants.as_mut() {
            r.remove_particles(sim.absorbed());
        }
        let totals = sim.totals()?;
        energy_length += write_row(energy_line(sim.steps(), dt, &totals, sim))?;
        let output = sim.time() >= next_output - tol;
        let t = sim.time();
        if output {
            let p = write_snap(sim, snapshots, dt)?;
            if let (Some(r), Some(p)) = (remnants.as_mut(), &p) {
                // The rows of the remnant tables at outputs (point masses included).
                let none = PointMasses::new();
                r.snapshot_with_point_masses(p, sim.point_masses().unwrap_or(&none), t)?;
            }
        } else if gravity.is_some() {
            // The core separations at every step (for the periastron times).
            if let Some(p) = sim.writer_state(Some(&members))? {
                if let Some(r) = remnants.as_mut() {
                    r.observe(&p, t)?;
                }
            }
        }
        if output {
            snapshots += 1;
            next_output = (next_output + interval).min(end);
        }
        save(
            Save::Due,
            sim,
            snapshots,
            next_output,
            energy_length,
            remnants.as_ref(),
        )?;
        progress(sim.time(), sim.steps());
    }
    if !stopped {
        // The folder's checkpoint brought up to the end.
        save(
            Save::End,
            sim,
            snapshots,
            next_output,
            energy_length,
            remnants.as_ref(),
        )?;
    }
    let (floored, floor_energy) = sim.floors()?;
    Ok(RunSummary {
        steps: sim.steps(),
        snapshots,
        first,
        last: sim.totals()?,
        floored,
        floor_energy,
        events: remnants.map(|r| r.tracker().events()).unwrap_or_default(),
        stopped,
        resumed_from,
    })
}

/// Removes the snapshots `out<digits>.sph` and `out<digits>.hdf5` of `out_dir` with an index of
/// `from` or more (those an interrupted run wrote after its checkpoint).
fn remove_snapshots_from(out_dir: &std::path::Path, from: usize) -> Result<()> {
    let entries = std::fs::read_dir(out_dir).map_err(|e| Error::io(out_dir, e))?;
    for entry in entries {
        let entry = entry.map_err(|e| Error::io(out_dir, e))?;
        let name = entry.file_name();
        let Some(index) = name
            .to_str()
            .and_then(snapshot_index)
            .and_then(|d| d.parse::<usize>().ok())
        else {
            continue;
        };
        if index >= from {
            let path = out_dir.join(&name);
            std::fs::remove_file(&path).map_err(|e| Error::io(&path, e))?;
        }
    }
    Ok(())
}

/// How close to an output time (or the end time) the time must come to count as on it: 10⁻¹² of
/// the larger of `end` and `interval` (the round-off of the summed steps), but at most 10⁻⁶ of
/// `interval`, so that no end time, however large, makes every step an output.
pub(crate) fn output_tolerance(end: f64, interval: f64) -> f64 {
    (1e-12 * end.max(interval)).min(1e-6 * interval)
}

/// The step toward the next output, `to_output` ahead, when the physics allows `allowed`: the
/// whole way when `allowed` reaches it (within `tol`, [`output_tolerance`]), half the way when
/// `allowed` covers more than half (so that no sliver of a step is left), else `allowed`.
pub(crate) fn step_towards_output(allowed: f64, to_output: f64, tol: f64) -> f64 {
    if allowed >= to_output - tol {
        to_output
    } else if allowed > 0.5 * to_output {
        0.5 * to_output
    } else {
        allowed
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The outputs the time loop of [`run`] makes with a constant allowed step `allowed`, up to
    /// `steps` steps: (steps taken, outputs written after the first).
    fn outputs(end: f64, interval: f64, allowed: f64, steps: usize) -> (usize, usize) {
        let tol = output_tolerance(end, interval);
        let (mut time, mut next, mut written) = (0.0, interval.min(end), 0);
        for step in 0..steps {
            if time >= end - tol {
                return (step, written);
            }
            time += step_towards_output(allowed, next - time, tol);
            if time >= next - tol {
                written += 1;
                next = (next + interval).min(end);
            }
        }
        (steps, written)
    }

    #[test]
    fn a_large_end_time_does_not_make_every_step_an_output() {
        // Steps of 0.01 toward outputs every 0.05: one output every five steps, whatever the end.
        for end in [0.2, 1e6, 1e300] {
            let (steps, written) = outputs(end, 0.05, 0.01, 100);
            assert_eq!(steps, if end == 0.2 { 20 } else { 100 }, "end {end}");
            assert_eq!(written, steps / 5, "end {end}");
        }
        assert!(output_tolerance(1e300, 0.05) <= 0.05e-6);
        // The ordinary tolerance is unchanged where the end is within 10⁶ intervals.
        assert_eq!(output_tolerance(0.2, 0.05), 1e-12 * 0.2);
        assert_eq!(output_tolerance(0.01, 0.05), 1e-12 * 0.05);
        assert_eq!(step_towards_output(1.0, 0.05, 1e-13), 0.05);
        assert_eq!(step_towards_output(0.03, 0.05, 1e-13), 0.025);
        assert_eq!(step_towards_output(0.01, 0.05, 1e-13), 0.01);
    }
}
