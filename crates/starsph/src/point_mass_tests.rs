//! Runs with point masses: a Kepler orbit, a point mass moving through a gas sphere, accretion,
//! bit-identity over thread counts, snapshots, parameters and the errors of a run that cannot
//! have point masses.

use crate::eos::IdealGas;
use crate::error::Error;
use crate::gravity::{GravityOptions, SolverKind};
use crate::kernel::KernelChoice;
use crate::math::{norm2, Vec3};
use crate::params::RunParameters;
use crate::particles::Particles;
use crate::point_mass::PointMasses;
use crate::simulation::{Diagnostics, Physics, Simulation};

/// Physics of the tests: M4, ideal gas γ = 5/3, N_N = 20, direct self-gravity with G = 1.
fn physics() -> Physics {
    Physics::new(
        KernelChoice::M4,
        Box::new(IdealGas::new(5.0 / 3.0).unwrap()),
        20,
    )
    .with_gravity(Some(GravityOptions {
        solver: SolverKind::Direct,
        ..Default::default()
    }))
}

/// `n` gas particles of total mass `mass` spread in a ball of radius `radius` about `centre`
/// (a deterministic xorshift sequence), at rest, with specific internal energy `u`.
fn ball(n: usize, mass: f64, radius: f64, centre: Vec3, u: f64) -> Particles {
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    let mut p = Particles::zeroed(n);
    let mut i = 0;
    while i < n {
        let x = [next(), next(), next()];
        if norm2(&x) > 1.0 {
            continue;
        }
        p.position[i] = std::array::from_fn(|k| centre[k] + radius * x[k]);
        p.mass[i] = mass / n as f64;
        p.internal_energy[i] = u;
        p.smoothing_length[i] = 0.3 * radius;
        p.mean_molecular_weight[i] = 0.6;
        i += 1;
    }
    p
}

/// Σ m |v| of the gas and the point masses: the scale against which momentum round-off is
/// judged.
fn momentum_scale(sim: &Simulation) -> f64 {
    let p = &sim.particles;
    let pm = &sim.point_masses;
    (0..p.len())
        .map(|i| p.mass[i] * norm2(&p.velocity[i]).sqrt())
        .chain((0..pm.len()).map(|k| pm.mass[k] * norm2(&pm.velocity[k]).sqrt()))
        .sum()
}

fn total_mass(sim: &Simulation) -> f64 {
    sim.particles
        .mass
        .iter()
        .chain(&sim.point_masses.mass)
        .sum()
}

/// Two point masses of mass 1 on a circular orbit of separation 1 (period 2π/√2), with a wisp
/// of cold gas far away (10⁻¹² of their mass, 1000 away) to make a valid run.
fn kepler() -> Simulation {
    let gas = ball(30, 1e-12, 1.0, [1000.0, 0.0, 0.0], 1e-8);
    let mut pm = PointMasses::new();
    // v = √(G M / r) / 2 each about the centre of mass, M = 2, r = 1.
    let v = 0.5 * 2f64.sqrt();
    pm.push([0.5, 0.0, 0.0], [0.0, v, 0.0], 1.0, 0.01);
    pm.push([-0.5, 0.0, 0.0], [0.0, -v, 0.0], 1.0, 0.01);
    Simulation::with_point_masses(physics(), gas, pm).unwrap()
}

#[test]
fn two_point_masses_keep_a_kepler_orbit() {
    let mut sim = kepler();
    let period = 2.0 * std::f64::consts::PI / 2f64.sqrt();
    let e0 = sim.diagnostics().total();
    // The acceleration criterion C_a √(ε/|a|) = 0.3 × 0.1 sets Δt = 0.03: ~150 steps an orbit.
    let dt = sim.allowed_dt();
    assert!((dt - 0.03).abs() < 1e-12, "{dt}");
    let angle = |sim: &Simulation| {
        let x = sim.point_masses.position[0];
        let y = sim.point_masses.position[1];
        (x[1] - y[1]).atan2(x[0] - y[0])
    };
    let mut last = angle(&sim);
    let mut turns = 0;
    let mut crossed = None;
    while sim.time < 1.2 * period {
        let t0 = sim.time;
        let dt = sim.allowed_dt();
        sim.advance(dt).unwrap();
        let a = angle(&sim);
        if last < 0.0 && a >= 0.0 && crossed.is_none() {
            turns += 1;
            // The time the angle passed 0, interpolated linearly within the step.
            crossed = Some(t0 + dt * (-last) / (a - last));
        }
        last = a;
        let d = sim.point_masses.position[0][0] - sim.point_masses.position[1][0];
        let r = norm2(&std::array::from_fn(|k| {
            sim.point_masses.position[0][k] - sim.point_masses.position[1][k]
        }))
        .sqrt();
        // The leapfrog keeps a circular orbit's radius to O((ω Δt)²), (1.41 × 0.03)² = 2 × 10⁻³.
        assert!(
            (r - 1.0).abs() < 5e-3,
            "t = {}: r = {r} (dx = {d})",
            sim.time
        );
    }
    assert_eq!(turns, 1);
    // Period to the leapfrog's phase error, O((ω Δt)²) per orbit, and the interpolation of the
    // crossing (second order in Δt as well): 2 × 10⁻³ relative.
    let t = crossed.unwrap();
    assert!((t - period).abs() < 2e-3 * period, "{t} vs {period}");
    // Energy to the same order: the leapfrog's energy error is bounded and O((ω Δt)²).
    let e1 = sim.diagnostics().total();
    assert!((e1 - e0).abs() < 2e-3 * e0.abs(), "{e0} → {e1}");
    // The centre of mass stays at rest: momentum to round-off.
    let p = sim.diagnostics().momentum;
    assert!(norm2(&p).sqrt() < 1e-13, "{p:?}");
}

/// A gas sphere of mass 1 and radius 1 with a point mass of 0.3 moving through it.
fn sphere_with_point_mass(accretion_radius: f64) -> Simulation {
    let gas = ball(300, 1.0, 1.0, [0.0; 3], 0.1);
    let mut pm = PointMasses::new();
    pm.push([0.2, 0.0, 0.05], [0.0, 0.4, 0.1], 0.3, 0.1);
    pm.accretion_radius[0] = accretion_radius;
    Simulation::with_point_masses(physics(), gas, pm).unwrap()
}

#[test]
fn a_point_mass_in_a_gas_sphere_conserves_momentum_and_angular_momentum() {
    let mut sim = sphere_with_point_mass(0.0);
    let d0 = sim.diagnostics();
    for _ in 0..15 {
        let dt = sim.allowed_dt();
        sim.advance(dt).unwrap();
    }
    let d1 = sim.diagnostics();
    // Direct gas gravity, antisymmetric SPH pair forces and symmetrised point-mass pairs: the
    // momentum changes only by the rounding of the summed forces, a few hundred pair terms per
    // body and step: 10⁻¹² of Σ m|v| is far above that (~10⁻¹⁴) and far below any real force.
    let scale = momentum_scale(&sim);
    for k in 0..3 {
        assert!(
            (d1.momentum[k] - d0.momentum[k]).abs() < 1e-12 * scale,
            "p{k}: {} → {}",
            d0.momentum[k],
            d1.momentum[k]
        );
    }
    // Angular momentum: every pair force is central, so it too is conserved to round-off of
    // the sums (times the lever arm ≤ 2): 10⁻¹¹ of Σ m|v|. (A tree would add its own error; the
    // direct sum is used here.)
    for k in 0..3 {
        assert!(
            (d1.angular_momentum[k] - d0.angular_momentum[k]).abs() < 1e-11 * scale,
            "l{k}: {} → {}",
            d0.angular_momentum[k],
            d1.angular_momentum[k]
        );
    }
    // Energy: the leapfrog's error over 15 steps of this unrelaxed, viscous sphere; the
    // viscosity's heating balances its drag, so the total drifts only by the integration
    // error, here under 1 %.
    let drift = (d1.total() - d0.total()).abs() / d0.total().abs();
    assert!(drift < 1e-2, "energy drift {drift}");
    assert!(sim.point_masses.potential[0] < 0.0);
}

#[test]
fn accretion_conserves_mass_momentum_and_angular_momentum() {
    let mut sim = sphere_with_point_mass(0.35);
    let n0 = sim.particles.len();
    let (m0, d0) = (total_mass(&sim), sim.diagnostics());
    for _ in 0..3 {
        let dt = sim.allowed_dt();
        sim.advance(dt).unwrap();
    }
    let absorbed = n0 - sim.particles.len();
    assert!(absorbed > 0, "nothing accreted");
    let pm = &sim.point_masses;
    assert_eq!(pm.accreted_count[0] as usize, absorbed);
    assert_eq!(sim.particles.len() + absorbed, n0);
    // Mass: the absorbed masses added once each, to round-off (a few ulps of the total).
    assert!((total_mass(&sim) - m0).abs() < 1e-14 * m0);
    assert!((pm.mass[0] - 0.3 - pm.accreted_mass[0]).abs() < 1e-15);
    let d1 = sim.diagnostics();
    // Momentum and angular momentum (orbital + spin): the steps and the absorption are both
    // exact to round-off (absorb's identity; tolerances as in the test without accretion).
    let scale = momentum_scale(&sim);
    for k in 0..3 {
        assert!((d1.momentum[k] - d0.momentum[k]).abs() < 1e-12 * scale);
        assert!((d1.angular_momentum[k] - d0.angular_momentum[k]).abs() < 1e-11 * scale);
    }
    // The energy budget: total + what accretion took out is conserved to the integrator's
    // error (1 %, as above).
    let budget = d1.total() + sim.accreted_energy;
    assert!(sim.accreted_energy != 0.0);
    assert!((budget - d0.total()).abs() < 1e-2 * d0.total().abs());
    // The survivors keep their order and the rates match their number.
    assert_eq!(sim.signal_speed.len(), sim.particles.len());
    assert_eq!(sim.pressure.len(), sim.particles.len());
}

#[test]
fn results_are_bit_identical_for_any_thread_count() {
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut sim = sphere_with_point_mass(0.35);
            for _ in 0..3 {
                let dt = sim.allowed_dt();
                sim.advance(dt).unwrap();
            }
            (
                sim.particles.clone(),
                sim.point_masses.clone(),
                sim.diagnostics(),
            )
        })
    };
    let one = run(1);
    for threads in [2, 5] {
        let many = run(threads);
        assert_eq!(one.0, many.0, "{threads} threads: gas");
        assert_eq!(one.1, many.1, "{threads} threads: point masses");
        assert_eq!(one.2, many.2, "{threads} threads: totals");
    }
}

#[test]
fn diagnostics_include_the_point_masses() {
    let sim = kepler();
    let gas = Diagnostics::of(&sim.particles, 0.0);
    let all = sim.diagnostics();
    // Each point mass has kinetic energy ½ × 1 × ½ = 0.25; the gas almost none.
    assert!((all.kinetic - gas.kinetic - 0.5).abs() < 1e-14);
    // E_pot of the pair: −G m m / r = −1 (Newtonian beyond 2ε), halved over both φ.
    assert!((all.potential - gas.potential + 1.0).abs() < 1e-9);
    assert!((all.angular_momentum[2] - gas.angular_momentum[2] - 2f64.sqrt() / 2.0).abs() < 1e-14);
}

#[test]
fn point_masses_need_gravity_and_open_boundaries() {
    let gas = ball(30, 1.0, 1.0, [0.0; 3], 0.1);
    let mut pm = PointMasses::new();
    pm.push([0.0; 3], [0.0; 3], 1.0, 0.1);
    let no_gravity = physics().with_gravity(None);
    match Simulation::with_point_masses(no_gravity, gas.clone(), pm.clone()) {
        Err(Error::InvalidParameter { name, message }) => {
            assert_eq!(name, "gravity");
            assert!(message.contains("[gravity]"), "{message}");
        }
        other => panic!("{:?}", other.map(|_| ())),
    }
    pm.softening[0] = 0.0;
    assert!(matches!(
        Simulation::with_point_masses(physics(), gas, pm),
        Err(Error::InvalidPointMass {
            index: 0,
            field: "h",
            ..
        })
    ));
}

const BASE: &str = r#"
[run]
end_time = 0.1
output_interval = 0.1
[eos]
kind = "ideal"
gamma = 1.6666666666666667
[gravity]
solver = "direct"
[initial]
kind = "file"
path = "gas.sph"
"#;

#[test]
fn point_masses_in_the_parameters_are_checked_key_by_key() {
    let path = std::path::Path::new("p.toml");
    let good = format!(
        "{BASE}\n[[point_masses]]\nmass = 1.5\nposition = [1.0, 0.0, 0.0]\nsoftening = 0.1\n\
         \n[[point_masses]]\nmass = 0.5\nposition = [0.0, 2.0, 0.0]\nvelocity = [0.0, 0.0, 1.0]\n\
         softening = 0.05\naccretion_radius = 0.2\n"
    );
    let params = RunParameters::from_toml(&good, path).unwrap();
    let pm = params.point_masses();
    assert_eq!(pm.len(), 2);
    assert_eq!((pm.mass[1], pm.accretion_radius[1]), (0.5, 0.2));
    assert_eq!(pm.velocity[1], [0.0, 0.0, 1.0]);
    assert_eq!(pm.velocity[0], [0.0; 3]);
    // A bad value names the entry and the key.
    for (from, to, key) in [
        (
            "softening = 0.05",
            "softening = 0.0",
            "point_masses[1].softening",
        ),
        ("mass = 0.5", "mass = -1.0", "point_masses[1].mass"),
        (
            "accretion_radius = 0.2",
            "accretion_radius = -0.2",
            "point_masses[1].accretion_radius",
        ),
        (
            "position = [0.0, 2.0, 0.0]",
            "position = [0.0, inf, 0.0]",
            "point_masses[1].position",
        ),
    ] {
        match RunParameters::from_toml(&good.replace(from, to), path) {
            Err(Error::InvalidParameter { name, .. }) => assert_eq!(name, key),
            other => panic!("{to}: {other:?}"),
        }
    }
    // An unknown key: a parse error with its line.
    let unknown = good.replace("softening = 0.1\n", "softening = 0.1\nradius = 3.0\n");
    let line = unknown
        .lines()
        .position(|l| l.starts_with("radius"))
        .unwrap()
        + 1;
    match RunParameters::from_toml(&unknown, path) {
        Err(Error::Parse {
            line: l, message, ..
        }) => {
            assert_eq!(l, line);
            assert!(message.contains("radius"), "{message}");
        }
        other => panic!("{other:?}"),
    }
    // A missing key, and point masses without gravity.
    let missing = good.replace("softening = 0.1\n", "");
    assert!(matches!(
        RunParameters::from_toml(&missing, path),
        Err(Error::Parse { .. })
    ));
    let no_gravity = good.replace("[gravity]\nsolver = \"direct\"\n", "");
    match RunParameters::from_toml(&no_gravity, path) {
        Err(Error::InvalidParameter { name, .. }) => assert_eq!(name, "gravity"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn a_snapshot_with_point_masses_starts_a_run_with_them() {
    let dir = std::env::temp_dir().join(format!("starsph-pm-start-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let gas = ball(40, 1.0, 1.0, [0.0; 3], 0.1);
    let mut pm = PointMasses::new();
    pm.push([0.1, 0.0, 0.0], [0.0, 0.2, 0.0], 0.4, 0.05);
    let snap = crate::io::SphSnapshot {
        particles: gas,
        ..Default::default()
    };
    crate::io::sph::write_with_point_masses(&dir.join("gas.sph"), &snap, &pm).unwrap();
    let text = format!(
        "{BASE}\n[[point_masses]]\nmass = 0.1\nposition = [3.0, 0.0, 0.0]\nsoftening = 0.1\n"
    );
    let params = RunParameters::from_toml(&text, &dir.join("p.toml")).unwrap();
    let (p, start) = crate::simulation::initial_state(&params, &dir).unwrap();
    assert_eq!(p.len(), 40);
    assert_eq!(start.len(), 2);
    assert_eq!(start.position[0], pm.position[0]);
    assert_eq!(start.mass[1], 0.1);
    // A distributed run refuses them, naming the parameter.
    let out = dir.join("out");
    let r = crate::comm::run_ranks(2, |comm| {
        crate::distributed_run::run_distributed(
            &comm,
            &params,
            &dir,
            &out,
            &Default::default(),
            || false,
            |_, _| {},
        )
        .map(|_| ())
    })
    .unwrap();
    for r in r {
        match r {
            Err(Error::InvalidParameter { name, message }) => {
                assert_eq!(name, "point_masses");
                assert!(message.contains("not support"), "{message}");
            }
            other => panic!("{other:?}"),
        }
    }
    assert!(!out.join("energy.csv").exists());
    std::fs::remove_dir_all(&dir).unwrap();
}
