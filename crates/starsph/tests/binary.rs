//! Binaries relaxed in the corotating frame (`[initial] kind = "binary"`), then followed in the
//! inertial frame, and a spinning star.
//!
//! * A detached equal-mass binary of n = 1.5 polytropes at a = 4 R (each star well inside its
//!   Roche lobe, r_L ≈ 0.38 a = 1.5 R): its separation stays within 1 % of a, and L_z within
//!   the tree's error, over the orbits followed.
//! * A contact binary at a = 2.4 R (each star over its Roche lobe, r_L ≈ 0.91 R) merges within
//!   10 orbits.
//! * A star relaxed to rigid rotation turns with L_z = I Ω.

use starsph::corotating::{angular_momentum_z, centre_of_mass, moment_of_inertia_z, star_centres};
use starsph::params::{InitialSection, RunParameters};
use starsph::setup::binary::CorotatingBinary;
use starsph::simulation::{Physics, Simulation};
use starsph::{Error, Particles};
use std::path::Path;

fn params(separation: f64, particles: usize, corotating_time: f64) -> RunParameters {
    let text = format!(
        r#"
[run]
end_time = 1.0
output_interval = 1.0
max_steps = 200000

[sph]
neighbours = 32

[eos]
kind = "ideal"
gamma = 1.6666666666666667

[gravity]
solver = "tree"
theta = 0.35

[initial]
kind = "binary"
star = {{ profile = {{ kind = "polytrope", n = 1.5 }}, particles = {particles} }}
relax_time = 2.0
damping_time = 1.0
separation = {separation}
corotating_time = {corotating_time}
"#
    );
    RunParameters::from_toml(&text, Path::new("binary.toml")).unwrap()
}

fn binary(run: &RunParameters) -> CorotatingBinary {
    run.validate().unwrap();
    let InitialSection::Binary(b) = &run.initial else {
        panic!("a binary")
    };
    b.build_binary(run, Path::new(".")).unwrap()
}

/// One sample of an orbit: t, the separation of the stars' centres of mass, L_z about the
/// centre of mass.
#[derive(Clone, Copy, Debug)]
struct Sample {
    t: f64,
    separation: f64,
    lz: f64,
}

fn sample(p: &Particles, t: f64) -> Sample {
    let zero = vec![[0.0; 3]; p.len()];
    let c = star_centres(&p.star, &p.mass, &p.position, &zero);
    let d: f64 = (0..3)
        .map(|k| (c[1].position[k] - c[0].position[k]).powi(2))
        .sum::<f64>()
        .sqrt();
    Sample {
        t,
        separation: d,
        lz: angular_momentum_z(p, centre_of_mass(p)),
    }
}

/// The binary followed in the inertial frame (no relaxation) to `end`, sampled every `every`,
/// or until `stop` holds for the samples so far.
fn evolve(
    run: &RunParameters,
    particles: Particles,
    end: f64,
    every: f64,
    stop: impl Fn(&[Sample]) -> bool,
) -> Vec<Sample> {
    let mut sim = Simulation::new(Physics::from_params(run).unwrap(), particles).unwrap();
    let mut out = vec![sample(&sim.particles, 0.0)];
    let mut next = every;
    while sim.time < end * (1.0 - 1e-12) && !stop(&out) {
        let dt = sim.allowed_dt().min(next - sim.time);
        sim.advance(dt).unwrap();
        if sim.time >= next * (1.0 - 1e-12) {
            let s = sample(&sim.particles, sim.time);
            println!(
                "t = {:8.3}  a = {:.5}  L_z = {:.15}",
                s.t, s.separation, s.lz
            );
            out.push(s);
            next += every;
        }
    }
    out
}

fn period(a: f64, m: f64) -> f64 {
    std::f64::consts::TAU * (a.powi(3) / m).sqrt()
}

/// A detached binary at a = 4 R: the corotating relaxation gives Ω within 1 % of Kepler's
/// (tidal and rotational distortion raise it by ~ (R/a)⁵ k₂ terms, ≲ 10⁻³ here, the
/// resolution's softened potential by less than 1 %), and in the inertial frame the separation
/// stays within 1 % of a and L_z is conserved to 10⁻¹⁰ relative over the 5 orbits followed (the
/// tree removes the net torque of its far field, so L_z is kept to round-off, ~10⁻¹⁶ a step,
/// summed over ~3 000 steps; the tree's force error, ~10⁻³ at θ = 0.35, would show as a drift
/// far above that).
/// Measured (300 particles per star): Ω = 0.177045 against Kepler's 0.176777 (+0.15 %), the
/// separation between 3.9997 and 4.0059, L_z = 1.4914435364225(5) to 3·10⁻¹⁵.
#[test]
fn detached_binary_keeps_its_separation_and_angular_momentum() {
    let (a, orbits) = (4.0, orbits_to_follow());
    let run = params(a, particles_per_star(), 0.1);
    let b = binary(&run);
    let kepler = (2.0 / a.powi(3)).sqrt();
    println!(
        "Ω = {:.6} (Kepler {kepler:.6}); Ω² during the relaxation: {:?}",
        b.omega,
        b.history
            .iter()
            .step_by(b.history.len().div_ceil(10))
            .collect::<Vec<_>>()
    );
    assert!((b.omega / kepler - 1.0).abs() < 0.01, "Ω = {}", b.omega);
    let p = period(a, 2.0);
    let samples = evolve(&run, b.particles, orbits * p, p / 8.0, |_| false);
    let l0 = samples[0].lz;
    for s in &samples {
        assert!(
            (s.separation / a - 1.0).abs() < 0.01,
            "t = {}: separation {}",
            s.t,
            s.separation
        );
        assert!(
            (s.lz / l0 - 1.0).abs() < 1e-10,
            "t = {}: L_z {} vs {l0}",
            s.t,
            s.lz
        );
    }
}

/// Particles per star: 300 (`STARSPH_BINARY_PARTICLES` overrides it for a run by hand).
fn particles_per_star() -> usize {
    std::env::var("STARSPH_BINARY_PARTICLES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(300)
}

/// Orbits the detached binary is followed for: 5 (`STARSPH_BINARY_ORBITS` overrides it).
fn orbits_to_follow() -> f64 {
    std::env::var("STARSPH_BINARY_ORBITS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(5.0)
}

/// A contact binary at a = 2.4 R merges within 10 orbits: the stars' centres of mass (by
/// particle identity) come within 0.5 R of each other, and stay within 1 R for the half orbit
/// followed after (one remnant: two cores apart would have been at least ~2 R apart, the
/// tagged centres of mass of the mixed remnant wander by a few tenths of R about its centre).
/// L_z is conserved to 10⁻¹⁰ through the merger (round-off, as for the detached binary). Measured with 300 particles
/// per star: merged at t ≈ 21, 1.3 orbits (P = 16.5).
#[test]
fn contact_binary_merges() {
    let a = 2.4;
    let run = params(a, particles_per_star(), 0.2);
    let b = binary(&run);
    println!(
        "Ω = {:.6} (Kepler {:.6})",
        b.omega,
        (2.0 / a.powi(3)).sqrt()
    );
    let p = period(a, 2.0);
    let merged_at = |s: &[Sample]| s.iter().position(|x| x.separation < 0.5);
    let samples = evolve(&run, b.particles, 10.0 * p, p / 8.0, |s| {
        merged_at(s).is_some_and(|i| s.len() > i + 4)
    });
    let i = merged_at(&samples).expect("merged within 10 orbits");
    println!(
        "merged at t = {} ({} orbits)",
        samples[i].t,
        samples[i].t / p
    );
    assert!(
        samples[i..].iter().all(|s| s.separation < 1.0),
        "{samples:?}"
    );
    let l0 = samples[0].lz;
    assert!(
        samples.iter().all(|s| (s.lz / l0 - 1.0).abs() < 1e-10),
        "{samples:?}"
    );
}

/// A star relaxed to rigid rotation (a collision's star with `omega_spin`) turns with
/// L_z = I Ω of its particles to round-off (1e-12 relative: one sum each of ~300 terms), and
/// with no net momentum.
#[test]
fn a_spun_up_star_has_angular_momentum_i_omega() {
    let omega = 0.2;
    let text = format!(
        r#"
[run]
end_time = 1.0
output_interval = 1.0

[sph]
neighbours = 32

[eos]
kind = "ideal"
gamma = 1.6666666666666667

[gravity]
solver = "tree"
theta = 0.35

[initial]
kind = "collision"
star = {{ profile = {{ kind = "polytrope", n = 1.5 }}, particles = 300, omega_spin = {omega} }}
relax_time = 2.0
periastron = 0.5
separation = 4.0
"#
    );
    let run = RunParameters::from_toml(&text, Path::new("spin.toml")).unwrap();
    run.validate().unwrap();
    let p = starsph::setup::initial_particles(&run, Path::new(".")).unwrap();
    for tag in [1, 2] {
        let star = Particles {
            position: (0..p.len())
                .filter(|&i| p.star[i] == tag)
                .map(|i| p.position[i])
                .collect(),
            velocity: (0..p.len())
                .filter(|&i| p.star[i] == tag)
                .map(|i| p.velocity[i])
                .collect(),
            mass: (0..p.len())
                .filter(|&i| p.star[i] == tag)
                .map(|i| p.mass[i])
                .collect(),
            ..Particles::zeroed(0)
        };
        let c = centre_of_mass(&star);
        // The star's own rotation: its mean (orbital) velocity taken away.
        let mut own = star.clone();
        let m: f64 = own.mass.iter().sum();
        let mean: Vec<f64> = (0..3)
            .map(|k| {
                own.mass
                    .iter()
                    .zip(&own.velocity)
                    .map(|(mi, v)| mi * v[k])
                    .sum::<f64>()
                    / m
            })
            .collect();
        for v in &mut own.velocity {
            for k in 0..3 {
                v[k] -= mean[k];
            }
        }
        let (l, i) = (angular_momentum_z(&own, c), moment_of_inertia_z(&own, c));
        println!("star {tag}: L_z = {l}, I Ω = {}", i * omega);
        assert!(
            (l / (i * omega) - 1.0).abs() < 1e-12,
            "{l} vs {}",
            i * omega
        );
    }
}

/// Every key of a binary is checked, and the error names it.
#[test]
fn binary_keys_are_checked_and_named() {
    let good = params(4.0, 300, 0.1);
    good.validate().unwrap();
    let text = |from: &str, to: &str| {
        let base = r#"
[run]
end_time = 1.0
output_interval = 1.0

[eos]
kind = "ideal"
gamma = 1.6666666666666667

[gravity]
solver = "tree"

[initial]
kind = "binary"
star = { profile = { kind = "polytrope", n = 1.5 }, particles = 300 }
relax_time = 2.0
damping_time = 1.0
separation = 4.0
corotating_time = 0.1
"#;
        assert!(base.contains(from), "{from}");
        base.replace(from, to)
    };
    let cases = [
        ("separation = 4.0", "separation = -1.0", "initial.separation"),
        ("separation = 4.0", "separation = 0.0", "initial.separation"),
        ("relax_time = 2.0", "relax_time = -1.0", "initial.relax_time"),
        ("damping_time = 1.0", "damping_time = 0.0", "initial.damping_time"),
        ("corotating_time = 0.1", "corotating_time = -0.5", "initial.corotating_time"),
        ("corotating_time = 0.1", "corotating_time = nan", "initial.corotating_time"),
        ("particles = 300 }", "particles = 0 }", "initial.star.particles"),
        ("particles = 300 }", "particles = 300, omega_spin = 0.1 }", "initial.star.omega_spin"),
        (
            "corotating_time = 0.1",
            "corotating_time = 0.1\nstar2 = { profile = { kind = \"polytrope\", n = 7.0 }, particles = 300 }",
            "initial.star2.profile.n",
        ),
        (
            "corotating_time = 0.1",
            "corotating_time = 0.1\nstar2 = { profile = { kind = \"polytrope\", n = 1.5 }, particles = 300, gamma = 1.4 }",
            "initial.star2.gamma",
        ),
        ("[gravity]\nsolver = \"tree\"\n", "", "gravity"),
        ("gamma = 1.6666666666666667", "gamma = 1.4", "eos.gamma"),
    ];
    for (from, to, key) in cases {
        let t = text(from, to);
        let err = RunParameters::from_toml(&t, Path::new("b.toml"))
            .and_then(|r| r.validate().map(|_| r))
            .expect_err(key);
        match &err {
            Error::InvalidParameter { name, .. } => assert_eq!(name, key, "{to}"),
            other => panic!("{to}: {other:?}"),
        }
    }
    // An unknown key is refused by name.
    let err = RunParameters::from_toml(
        &text("separation = 4.0", "separation = 4.0\nsepartion = 2.0"),
        Path::new("b.toml"),
    )
    .expect_err("unknown key");
    assert!(err.to_string().contains("separtion"), "{err}");
    // omega_spin where no set-up relaxes the star: a lone star, a collision without relaxation.
    let star = "[run]\nend_time = 1.0\noutput_interval = 1.0\n[eos]\nkind = \"ideal\"\ngamma = 1.6666666666666667\n[initial]\nkind = \"star\"\nprofile = { kind = \"polytrope\", n = 1.5 }\nparticles = 300\nomega_spin = 0.1\n";
    let collision = text(
        "kind = \"binary\"",
        "kind = \"collision\"\nperiastron = 1.0",
    )
    .replace("particles = 300 }", "particles = 300, omega_spin = 0.1 }")
    .replace("relax_time = 2.0", "relax_time = 0.0")
    .replace("corotating_time = 0.1\n", "");
    for (t, key) in [
        (star.to_string(), "initial.omega_spin"),
        (collision, "initial.star.omega_spin"),
        (
            text("particles = 300 }", "particles = 300, omega_spin = inf }"),
            "initial.star.omega_spin",
        ),
    ] {
        match RunParameters::from_toml(&t, Path::new("s.toml")).and_then(|r| r.validate()) {
            Err(Error::InvalidParameter { name, .. }) => assert_eq!(name, key, "{t}"),
            other => panic!("{t}: {other:?}"),
        }
    }
    // Stars that overlap at the separation: an error naming initial.separation, from the build.
    let overlapping = RunParameters::from_toml(
        &text("separation = 4.0", "separation = 1.5")
            .replace("relax_time = 2.0", "relax_time = 0.0"),
        Path::new("b.toml"),
    )
    .unwrap();
    overlapping.validate().unwrap();
    match starsph::setup::initial_particles(&overlapping, Path::new(".")) {
        Err(Error::InvalidParameter { name, .. }) => assert_eq!(name, "initial.separation"),
        other => panic!("{other:?}"),
    }
}
