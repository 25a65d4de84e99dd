//! The kick-drift-kick integrator of [`starsph::simulation`] driven step by step through
//! [`Simulation::new`] and [`Simulation::advance`], with [`Physics`] built directly (M4 kernel,
//! exact-N_N smoothing lengths, ideal gas): the properties the symmetric pair forces and the
//! leapfrog guarantee.
//!
//! 1. [`lattice_in_pressure_equilibrium_stays_at_rest`]: a uniform fcc lattice filling a periodic
//!    cube, uniform u, viscosity on: after 20 steps |v| and the displacements are round-off.
//! 2. [`linear_momentum_is_conserved_in_an_open_blob`] and
//!    [`linear_momentum_is_conserved_in_a_periodic_box`]: Σ m v to 1e-12 of Σ m |v|, viscosity on.
//! 3. [`angular_momentum_is_conserved_in_a_rotating_blob`]: Σ m x × v to 1e-10 of Σ m |x||v| for a
//!    sphere in solid-body rotation, no viscosity (central pair forces).
//! 4. [`energy_error_is_second_order_in_the_step`]: a small sound wave in a periodic fcc lattice,
//!    fixed steps T/16, T/32, T/64: |E(T) − E(0)| falls by ≈ 4 per halving of the step.
//! 5. [`steps_are_bit_identical_for_one_and_two_threads`].
//! 6. [`non_finite_state_stops_with_diverged`]: a NaN internal energy, or one so large that the
//!    forces overflow, is reported as [`Error::Diverged`] naming the step and a particle;
//!    [`non_finite_drift_stops_with_diverged`] (ignored: a library bug, see its docs) asks the same
//!    of a NaN velocity and of a step so long that the drift overflows.
//!
//! Figures quoted in the comments were measured on this suite; run
//! `cargo test -p starsph --test integrator_conservation -- --nocapture` to print them.

use starsph::boundary::PeriodicBox;
use starsph::eos::IdealGas;
use starsph::hydro::Viscosity;
use starsph::kernel::KernelChoice;
use starsph::math::{norm, sub};
use starsph::math::{Aabb, Vec3};
use starsph::params::SmoothingMode;
use starsph::setup::lattice::{lattice_cells, LatticeKind};
use starsph::setup::random::{uniform_random, uniform_random_density_one, Xoshiro256PlusPlus};
use starsph::simulation::{Diagnostics, Physics, Simulation};
use starsph::{Error, Particles};

/// Adiabatic index of every test (monatomic ideal gas).
const GAMMA: f64 = 5.0 / 3.0;

/// StarSmasher's default viscosity: Monaghan (1992) α = 1, β = 2 with the Balsara (1995) switch.
const VISCOSITY_ON: Viscosity = Viscosity::MonaghanBalsara {
    alpha: 1.0,
    beta: 2.0,
};

/// Sound speed of the ideal gas at specific internal energy `u`: c = √(γ (γ − 1) u).
fn sound_speed(u: f64) -> f64 {
    (GAMMA * (GAMMA - 1.0) * u).sqrt()
}

fn physics(neighbours: usize, viscosity: Viscosity, boundary: Option<PeriodicBox>) -> Physics {
    Physics::new(
        KernelChoice::M4,
        Box::new(IdealGas::new(GAMMA).unwrap()),
        neighbours,
    )
    .with_smoothing(SmoothingMode::Exact)
    .with_viscosity(viscosity)
    .with_boundary(boundary)
    .with_time_step_factors(0.3, 0.3)
}

/// Σ m |v|, the scale of the linear momentum.
fn momentum_scale(p: &Particles) -> f64 {
    (0..p.len()).map(|i| p.mass[i] * norm(&p.velocity[i])).sum()
}

/// Σ m |x| |v|, the scale of the angular momentum about the origin.
fn angular_momentum_scale(p: &Particles) -> f64 {
    (0..p.len())
        .map(|i| p.mass[i] * norm(&p.position[i]) * norm(&p.velocity[i]))
        .sum()
}

/// A random vector with components uniform in [−amplitude, amplitude).
fn random_vector(rng: &mut Xoshiro256PlusPlus, amplitude: f64) -> Vec3 {
    std::array::from_fn(|_| amplitude * (2.0 * rng.uniform_f64() - 1.0))
}

fn cube(lo: f64, hi: f64) -> Aabb {
    Aabb {
        lo: [lo; 3],
        hi: [hi; 3],
    }
}

/// The particles of `p` with |x| < `radius`.
fn cut_sphere(p: &Particles, radius: f64) -> Particles {
    let keep: Vec<usize> = (0..p.len())
        .filter(|&i| norm(&p.position[i]) < radius)
        .collect();
    let mut out = Particles::zeroed(keep.len());
    for (k, &i) in keep.iter().enumerate() {
        out.position[k] = p.position[i];
        out.mass[k] = p.mass[i];
    }
    out
}

/// `n` random particles in the unit cube [0, 1)³, periodic on every axis, u = 1, random velocities
/// of components up to 0.3 c.
fn periodic_random_box(n: usize, seed: u64) -> (Physics, Particles) {
    let bounds = cube(0.0, 1.0);
    let mut p = uniform_random_density_one(n, bounds, seed).unwrap();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x5eed);
    p.internal_energy.fill(1.0);
    for v in p.velocity.iter_mut() {
        *v = random_vector(&mut rng, 0.3 * sound_speed(1.0));
    }
    let b = PeriodicBox::from_aabb(&bounds, [true; 3]).unwrap();
    (physics(40, VISCOSITY_ON, Some(b)), p)
}

/// Advances `steps` steps of the step the current rates allow; returns the diagnostics after
/// each step, the initial state first.
fn run_allowed(sim: &mut Simulation, steps: usize) -> Vec<Diagnostics> {
    let mut out = vec![sim.diagnostics()];
    for _ in 0..steps {
        let dt = sim.allowed_dt();
        sim.advance(dt).unwrap();
        out.push(sim.diagnostics());
    }
    out
}

#[test]
fn lattice_in_pressure_equilibrium_stays_at_rest() {
    // 6³ fcc cells (864 particles) of edge 1/6 in the periodic unit cube: every site is equivalent,
    // so ρ, h and P are the same everywhere and every pair force has an opposite partner.
    let bounds = cube(0.0, 1.0);
    let cells = 6;
    let mut p = lattice_cells(LatticeKind::Fcc, [cells; 3], bounds).unwrap();
    let u = 1.0;
    p.internal_energy.fill(u);
    let c = sound_speed(u);
    let spacing = LatticeKind::Fcc.nearest_neighbour_distance(p.len() as f64);
    let start = p.position.clone();
    let b = PeriodicBox::from_aabb(&bounds, [true; 3]).unwrap();
    let mut sim = Simulation::new(physics(43, VISCOSITY_ON, Some(b)), p).unwrap();
    let h = sim.particles.smoothing_length[0];
    let a0 = sim
        .particles
        .acceleration
        .iter()
        .map(norm)
        .fold(0.0, f64::max);
    let mut t = 0.0;
    for _ in 0..20 {
        let dt = sim.allowed_dt();
        t += dt;
        sim.advance(dt).unwrap();
    }
    let p = &sim.particles;
    let v_max = p.velocity.iter().map(norm).fold(0.0, f64::max);
    let dx_max = (0..p.len())
        .map(|i| norm(&sub(&p.position[i], &start[i])))
        .fold(0.0, f64::max);
    let u_dev = p
        .internal_energy
        .iter()
        .map(|&x| (x - u).abs())
        .fold(0.0, f64::max);
    println!(
        "at rest: N = {}, t = {t:.4} ({:.2} sound crossings of h), initial max|a| h/c² = {:.3e}, \
         max|v|/c = {:.3e}, max|Δx|/spacing = {:.3e}, max|Δu|/u = {:.3e}",
        p.len(),
        t * c / h,
        a0 * h / (c * c),
        v_max / c,
        dx_max / spacing,
        u_dev / u
    );
    // The residual forces are round-off of sums of ~40 terms of size c²/h (≈ 1e-15 c²/h); over a
    // time of a few h/c they give |v| ≈ 1e-15 c. 1e-12 leaves three orders of margin and would
    // still catch any real (truncation-level) force, which on a lattice is zero only by symmetry.
    assert!(
        v_max <= 1e-12 * c,
        "max |v| = {v_max:e} = {:e} c",
        v_max / c
    );
    assert!(
        dx_max <= 1e-12 * spacing,
        "max |Δx| = {dx_max:e} = {:e} spacing",
        dx_max / spacing
    );
    assert!(u_dev <= 1e-12 * u, "max |Δu| = {u_dev:e}");
}

/// Runs 20 allowed steps and checks |P(t) − P(0)| ≤ 1e-12 Σ m|v| at every step; returns the worst
/// ratio.
fn check_momentum(mut sim: Simulation, what: &str) -> f64 {
    let mut scale = momentum_scale(&sim.particles);
    let p0 = sim.diagnostics().momentum;
    let mut worst = 0.0f64;
    for _ in 0..20 {
        let dt = sim.allowed_dt();
        sim.advance(dt).unwrap();
        scale = scale.max(momentum_scale(&sim.particles));
        let dp = norm(&sub(&sim.diagnostics().momentum, &p0));
        worst = worst.max(dp / scale);
    }
    println!(
        "{what}: N = {}, t = {:.4}, max |ΔP| / Σ m|v| = {worst:.3e}",
        sim.particles.len(),
        sim.time
    );
    // Each pair's two force terms are exact negatives (hydro module docs); what remains is the
    // rounding of m_j F_ij x_ij vs m_i F_ji x_ji, of the sums and of the kicks, ≈ 1e-16 per term,
    // growing at most like √(steps · N): measured ≈ 1e-17 to 1e-16, so 1e-12 is round-off with a
    // wide margin and any missing pair term (1/N_N ≈ 2e-2) fails it by ten orders.
    assert!(worst <= 1e-12, "{what}: |ΔP| / Σ m|v| = {worst:e}");
    worst
}

#[test]
fn linear_momentum_is_conserved_in_an_open_blob() {
    // A random sphere of radius 1 (about 400 particles of 800 in the cube), u = 1, random
    // velocities up to 0.5 c per component, open boundaries: it expands and shocks internally.
    let cube_particles = uniform_random(800, cube(-1.0, 1.0), 8.0, 11).unwrap();
    let mut p = cut_sphere(&cube_particles, 1.0);
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(12);
    p.internal_energy.fill(1.0);
    for v in p.velocity.iter_mut() {
        *v = random_vector(&mut rng, 0.5 * sound_speed(1.0));
    }
    let sim = Simulation::new(physics(40, VISCOSITY_ON, None), p).unwrap();
    check_momentum(sim, "open blob");
}

#[test]
fn linear_momentum_is_conserved_in_a_periodic_box() {
    let (phys, p) = periodic_random_box(500, 21);
    let sim = Simulation::new(phys, p).unwrap();
    check_momentum(sim, "periodic box");
}

#[test]
fn angular_momentum_is_conserved_in_a_rotating_blob() {
    // A sphere of radius 0.95 cut from 6³ fcc cells in [−1, 1]³ (about 390 particles), centred
    // on the origin, u = 1, rotating rigidly about a tilted axis with Ω R = 0.5 c, no viscosity.
    let lattice = lattice_cells(LatticeKind::Fcc, [6; 3], cube(-1.0, 1.0)).unwrap();
    let radius = 0.95;
    let mut p = cut_sphere(&lattice, radius);
    p.internal_energy.fill(1.0);
    let axis = [0.3, -0.2, 1.0];
    let omega_mag = 0.5 * sound_speed(1.0) / radius;
    let omega: Vec3 = std::array::from_fn(|k| omega_mag * axis[k] / norm(&axis));
    for i in 0..p.len() {
        let x = p.position[i];
        p.velocity[i] = [
            omega[1] * x[2] - omega[2] * x[1],
            omega[2] * x[0] - omega[0] * x[2],
            omega[0] * x[1] - omega[1] * x[0],
        ];
    }
    let mut sim = Simulation::new(physics(40, Viscosity::Off, None), p).unwrap();
    let history = run_allowed(&mut sim, 20);
    let l0 = history[0].angular_momentum;
    let scale = angular_momentum_scale(&sim.particles).max(
        history[0]
            .angular_momentum
            .iter()
            .map(|x| x.abs())
            .sum::<f64>(),
    );
    let worst = history
        .iter()
        .map(|d| norm(&sub(&d.angular_momentum, &l0)))
        .fold(0.0, f64::max)
        / scale;
    let e_drift = (history[20].total() - history[0].total()).abs() / history[0].total();
    println!(
        "rotating blob: N = {}, t = {:.4}, |L| = {:.4e}, max |ΔL| / Σ m|x||v| = {worst:.3e}, |ΔE|/E = {e_drift:.3e}",
        sim.particles.len(),
        sim.time,
        norm(&l0)
    );
    // Central pair forces: the (i, j) and (j, i) terms are exact negatives along x_ij, so
    // Σ m x × a vanishes up to the rounding of x_ij (≈ 1e-16 |x|); kicks change L by
    // Σ m x × a Δt/2 = 0 and drifts by Σ m Δt v × v = 0. Measured ≈ 1e-16; 1e-10 is the brief's
    // bound, far above round-off and far below any real torque (a missing pair gives ≈ 1e-2).
    assert!(worst <= 1e-10, "|ΔL| / Σ m|x||v| = {worst:e}");
}

/// A sound wave along x in a periodic fcc lattice of 8 × 3 × 3 cells of edge 1, u = 1, started as
/// v_x = A c sin(2π x / L) with A = 0.01 and no displacement; integrated to T = L / (4c) (about a
/// quarter period) with `steps` fixed steps. Returns (|E(T) − E(0)|, E(0)), after checking that
/// every particle kept its 43 neighbours.
fn sound_wave_energy_error(steps: usize) -> (f64, f64) {
    let cells = [8, 3, 3];
    let bounds = Aabb {
        lo: [0.0; 3],
        hi: [8.0, 3.0, 3.0],
    };
    let length = bounds.hi[0];
    let mut p = lattice_cells(LatticeKind::Fcc, cells, bounds).unwrap();
    let c = sound_speed(1.0);
    p.internal_energy.fill(1.0);
    for i in 0..p.len() {
        p.velocity[i][0] =
            0.01 * c * (2.0 * std::f64::consts::PI * p.position[i][0] / length).sin();
    }
    let b = PeriodicBox::from_aabb(&bounds, [true; 3]).unwrap();
    let mut sim = Simulation::new(physics(43, Viscosity::Off, Some(b)), p).unwrap();
    let e0 = sim.diagnostics().total();
    let end = length / (4.0 * c);
    let dt = end / steps as f64;
    for _ in 0..steps {
        sim.advance(dt).unwrap();
        // N_N = 43 closes the third fcc shell (1 + 12 + 6 + 24), so the support radius
        // ½ (d_43 + d_44) lies midway between the third (√3 d) and fourth (2 d) shells, 0.13 d
        // from each; the wave moves particles by ≈ 0.01 c / ω ≈ 0.002 d, so no neighbour enters
        // or leaves a support sphere and h, ρ and the forces stay smooth functions of the
        // positions. A changed neighbour set would make h jump and add an O(Δt) energy error.
        assert!(
            sim.particles.neighbour_count.iter().all(|&n| n == 43),
            "a neighbour set changed"
        );
    }
    ((sim.diagnostics().total() - e0).abs(), e0)
}

#[test]
fn energy_error_is_second_order_in_the_step() {
    // The semi-discrete equations conserve E = Σ ½ m v² + m u exactly (no viscosity, smooth h), so
    // E(T) − E(0) is the integrator's error. For a harmonic mode the KDK leapfrog has
    // E_n − E_0 ∝ Δt² ω² (q_n² − q_0²): with q_0 = 0 and T near a quarter period the error is near
    // its largest and the leading term is clean, so halving Δt divides it by 4 (1 + O(Δt²)).
    let runs: Vec<(usize, f64)> = [16, 32, 64]
        .iter()
        .map(|&s| (s, sound_wave_energy_error(s).0))
        .collect();
    let e0 = sound_wave_energy_error(1).1;
    for &(s, err) in &runs {
        println!("sound wave: T/{s}: |E(T) − E(0)| / E(0) = {:.4e}", err / e0);
    }
    for pair in runs.windows(2) {
        let ratio = pair[0].1 / pair[1].1;
        println!(
            "sound wave: error ratio T/{} : T/{} = {ratio:.4}",
            pair[0].0, pair[1].0
        );
        // Far above round-off: the smallest error is ≈ 1e-9 relative, against ≈ 1e-15 of
        // rounding of E. A ratio of 2 (first order) or 16 (an accidental cancellation) fails.
        assert!(
            pair[1].1 / e0 > 1e-11,
            "error {:e} too close to round-off",
            pair[1].1 / e0
        );
        assert!((3.0..=5.5).contains(&ratio), "ratio {ratio} is not ≈ 4");
    }
}

/// Positions, velocities and u after 5 steps of a periodic random box, run on `threads` threads.
fn five_steps_on(threads: usize) -> Particles {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        let (phys, p) = periodic_random_box(400, 31);
        let mut sim = Simulation::new(phys, p).unwrap();
        run_allowed(&mut sim, 5);
        sim.particles
    })
}

#[test]
fn steps_are_bit_identical_for_one_and_two_threads() {
    let one = five_steps_on(1);
    let two = five_steps_on(2);
    let bits = |v: &[Vec3]| -> Vec<[u64; 3]> { v.iter().map(|x| x.map(f64::to_bits)).collect() };
    assert_eq!(bits(&one.position), bits(&two.position), "positions differ");
    assert_eq!(
        bits(&one.velocity),
        bits(&two.velocity),
        "velocities differ"
    );
    let ubits = |u: &[f64]| -> Vec<u64> { u.iter().map(|x| x.to_bits()).collect() };
    assert_eq!(
        ubits(&one.internal_energy),
        ubits(&two.internal_energy),
        "internal energies differ"
    );
}

/// A periodic random box after two ordinary steps, ready for a third.
fn box_after_two_steps() -> Simulation {
    let (phys, p) = periodic_random_box(200, 41);
    let mut sim = Simulation::new(phys, p).unwrap();
    for _ in 0..2 {
        let dt = sim.allowed_dt();
        sim.advance(dt).unwrap();
    }
    sim
}

/// Checks that `result` is [`Error::Diverged`] at `step` in one of `fields` and that its message
/// names the step and the particle; returns the particle index.
fn expect_diverged(result: starsph::Result<()>, step: u64, fields: &[&str], what: &str) -> usize {
    match result {
        Err(e @ Error::Diverged { .. }) => {
            let message = e.to_string();
            let Error::Diverged {
                step: s,
                index,
                field,
                value,
            } = e
            else {
                unreachable!()
            };
            assert_eq!(s, step, "{what}: step");
            assert!(fields.contains(&field), "{what}: field {field}");
            assert!(!value.is_finite(), "{what}: value {value}");
            assert!(
                message.contains(&format!("step {step}"))
                    && message.contains(&format!("particle {index}")),
                "{what}: {message}"
            );
            println!("{what}: {message}");
            index
        }
        other => panic!("{what}: expected Error::Diverged at step {step}, got {other:?}"),
    }
}

#[test]
fn non_finite_state_stops_with_diverged() {
    // A NaN internal energy: the final kick leaves it NaN, and the check after the step names it.
    let mut sim = box_after_two_steps();
    let bad = 17;
    sim.particles.internal_energy[bad] = f64::NAN;
    let dt = sim.allowed_dt();
    let index = expect_diverged(sim.advance(dt), 3, &["u"], "NaN u");
    assert_eq!(index, bad);

    // A finite but absurd internal energy, u = 1e307: P/ρ² times the kernel gradient overflows,
    // the accelerations of the particle's neighbours become ±∞ or NaN, and so do their velocities.
    let mut sim = box_after_two_steps();
    sim.particles.internal_energy[bad] = 1e307;
    let dt = sim.allowed_dt();
    let index = expect_diverged(sim.advance(dt), 3, &["vx", "vy", "vz", "u"], "u = 1e307");
    assert!(index < sim.particles.len());
}

/// Regression test for a bug reported with this suite: a non-finite value made by the drift (a
/// NaN velocity, or a step so long that x + v Δt overflows) reaches the tree build or the box
/// check in the rate evaluation first, which returns `Error::InvalidParticle` without the step,
/// contrary to the `simulation` module docs. A check of x, v and u right after the drift in
/// `Simulation::advance` (`self.check_finite()?` after `self.step += 1`) makes this pass.
#[test]
fn non_finite_drift_stops_with_diverged() {
    let mut sim = box_after_two_steps();
    let bad = 17;
    sim.particles.velocity[bad][1] = f64::NAN;
    let dt = sim.allowed_dt();
    let index = expect_diverged(sim.advance(dt), 3, &["y", "vy"], "NaN vy");
    assert_eq!(index, bad);

    let mut sim = box_after_two_steps();
    expect_diverged(
        sim.advance(1e200),
        3,
        &["x", "y", "z", "vx", "vy", "vz"],
        "dt = 1e200",
    );
}
