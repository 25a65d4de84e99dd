//! Hydrodynamics with the ideal gas plus radiation ([`GasRadiation`]): the same properties as with
//! the ideal gas.
//!
//! 1. [`energy_error_is_second_order_with_gas_and_radiation`]: a small sound wave in a periodic
//!    fcc lattice at β = P_gas/P ≈ 0.5, no viscosity: the KDK leapfrog conserves
//!    E = Σ ½ m v² + m u to O(Δt²), as for the ideal gas in `integrator_conservation.rs`.
//! 2. [`a_particle_without_mu_is_an_error_naming_it`].
//! 3. [`run_records_the_composition_in_its_snapshots`]: `[eos] kind = "gas-radiation"` with X, Y, Z
//!    through [`run`]: every snapshot carries μ = 1/(2X + 3Y/4 + Z/2), and E is conserved.

use starsph::boundary::PeriodicBox;
use starsph::eos::{EquationOfState, GasRadiation, GAS_CONSTANT, RADIATION_CONSTANT};
use starsph::hydro::Viscosity;
use starsph::kernel::KernelChoice;
use starsph::math::Aabb;
use starsph::params::{RunParameters, SmoothingMode};
use starsph::setup::lattice::{lattice_cells, LatticeKind};
use starsph::simulation::{run, Physics, Simulation};
use starsph::Error;

/// A solar mixture, X = 0.7, Y = 0.28, Z = 0.02.
const MU: f64 = 1.0 / 1.62;

fn physics(eos: GasRadiation, boundary: PeriodicBox) -> Physics {
    Physics::new(KernelChoice::M4, Box::new(eos), 43)
        .with_smoothing(SmoothingMode::Exact)
        .with_viscosity(Viscosity::Off)
        .with_boundary(Some(boundary))
        .with_time_step_factors(0.3, 0.3)
}

/// The temperature (K) at which gas and radiation pressure are equal at density `rho`.
fn equal_pressure_temperature(rho: f64) -> f64 {
    (3.0 * rho * GAS_CONSTANT / (MU * RADIATION_CONSTANT)).cbrt()
}

/// |E(T) − E(0)| / E(0) of a sound wave of amplitude 1 % of c run to T ≈ a quarter period in
/// `steps` equal steps (the set-up of `integrator_conservation.rs`, with the gas + radiation).
fn sound_wave_energy_error(steps: usize) -> f64 {
    let bounds = Aabb {
        lo: [0.0; 3],
        hi: [8.0, 3.0, 3.0],
    };
    let length = bounds.hi[0];
    let mut p = lattice_cells(LatticeKind::Fcc, [8, 3, 3], bounds).unwrap();
    let t = equal_pressure_temperature(1.0);
    let (_, u) = GasRadiation::pressure_and_energy(1.0, t, MU);
    let eos = GasRadiation::per_particle();
    let c = eos.evaluate(1.0, u, MU).1;
    p.internal_energy.fill(u);
    p.mean_molecular_weight.fill(MU);
    for i in 0..p.len() {
        p.velocity[i][0] =
            0.01 * c * (2.0 * std::f64::consts::PI * p.position[i][0] / length).sin();
    }
    let b = PeriodicBox::from_aabb(&bounds, [true; 3]).unwrap();
    let mut sim = Simulation::new(physics(eos, b), p).unwrap();
    let e0 = sim.diagnostics().total();
    let dt = length / (4.0 * c) / steps as f64;
    for _ in 0..steps {
        sim.advance(dt).unwrap();
        // As in `integrator_conservation.rs`: N_N = 43 closes the third fcc shell, so no
        // neighbour set changes and h stays smooth.
        assert!(sim.particles.neighbour_count.iter().all(|&n| n == 43));
    }
    // The wave moved: E_kin changed by far more than the error measured.
    assert!(sim.diagnostics().kinetic > 0.0);
    (sim.diagnostics().total() - e0).abs() / e0
}

#[test]
fn energy_error_is_second_order_with_gas_and_radiation() {
    // E(T) − E(0) ∝ Δt² for the KDK leapfrog (the semi-discrete equations conserve E exactly:
    // du/dt = Σ m (P/ρ²) v·∇W holds for any P(ρ, u)); halving Δt divides it by ≈ 4. The
    // thresholds are those of the ideal-gas test: a ratio in [3, 5.5], above round-off.
    let coarse = sound_wave_energy_error(16);
    let fine = sound_wave_energy_error(32);
    println!("gas + radiation sound wave: |ΔE|/E = {coarse:.4e} (T/16), {fine:.4e} (T/32)");
    assert!(fine > 1e-13, "error {fine:e} too close to round-off");
    assert!(coarse < 1e-6, "error {coarse:e}");
    let ratio = coarse / fine;
    assert!((3.0..=5.5).contains(&ratio), "ratio {ratio} is not ≈ 4");
}

#[test]
fn a_particle_without_mu_is_an_error_naming_it() {
    let bounds = Aabb {
        lo: [0.0; 3],
        hi: [4.0, 3.0, 3.0],
    };
    let mut p = lattice_cells(LatticeKind::Fcc, [4, 3, 3], bounds).unwrap();
    p.internal_energy.fill(1.0);
    p.mean_molecular_weight.fill(MU);
    p.mean_molecular_weight[17] = 0.0;
    let b = PeriodicBox::from_aabb(&bounds, [true; 3]).unwrap();
    let err = Simulation::new(physics(GasRadiation::per_particle(), b), p.clone())
        .err()
        .expect("μ = 0 must be refused");
    assert!(
        matches!(
            err,
            Error::InvalidParticle {
                index: 17,
                field: "mu",
                ..
            }
        ),
        "{err}"
    );
    let message = err.to_string();
    assert!(
        message.contains("17") && message.contains("mu"),
        "{message}"
    );
    // With one μ for the run the particles' own μ are not read.
    assert!(Simulation::new(physics(GasRadiation::with_mu(MU).unwrap(), b), p).is_ok());
}

#[test]
fn run_records_the_composition_in_its_snapshots() {
    let text = r#"
[run]
end_time = 0.02
output_interval = 0.01

[sph]
neighbours = 43

[eos]
kind = "gas-radiation"
X = 0.7
Y = 0.28
Z = 0.02

[viscosity]
kind = "off"

[boundary]
lo = [0.0, 0.0, 0.0]
hi = [1.0, 1.0, 1.0]
periodic = [true, true, true]

[initial]
kind = "lattice"
lattice = "fcc"
particles = 256
internal_energy = 20.0
"#;
    let out = std::env::temp_dir().join(format!("starsph-gas-radiation-{}", std::process::id()));
    let params = RunParameters::from_toml(text, std::path::Path::new("p.toml")).unwrap();
    let summary = run(&params, &out, &out, &Default::default(), |_, _| {}).unwrap();
    let snapshots: Vec<_> = (0..summary.snapshots)
        .map(|k| starsph::io::sph::read(&out.join(format!("out{k:04}.sph"))).unwrap())
        .collect();
    std::fs::remove_dir_all(&out).unwrap();
    assert_eq!(snapshots.len(), 3);
    for s in &snapshots {
        assert!(s
            .particles
            .mean_molecular_weight
            .iter()
            .all(|&mu| (mu - MU).abs() < 1e-15));
    }
    // A uniform lattice in a periodic box stays in equilibrium: E holds to round-off.
    let drift = (summary.last.total() - summary.first.total()).abs() / summary.first.total();
    assert!(drift < 1e-12, "{drift:e}");
    assert!(summary.steps > 0);
}
