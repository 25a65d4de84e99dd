//! A star with a softened core relaxes and then holds its profile (docs/VALIDATION.md "The
//! giant's equilibrium"): an n = 1.5 polytrope (M = R = G = 1, γ = 5/3, N_N = 48) whose centre
//! is replaced by a point mass M_c = 0.1 and a cubic gas core in equilibrium with it
//! (`core_mass`, [`starsph::setup::star::softened_core`]), relaxed with StarSmasher's drag
//! (t_relax = 1 t_dyn) for 5 dynamical times t_dyn = √(R³/GM) with the core a body of the
//! relaxation, then evolved freely (no drag) for 10 t_dyn. Asserted at every t_dyn of the free
//! run against its start: the mass-weighted mean gas density within 2 r_c and the radius holding
//! 90 % of the gas mass, the total energy, and the core's distance from the centre of mass.

use starsph::params::RunParameters;
use starsph::particles::Particles;
use starsph::point_mass::PointMasses;
use starsph::simulation::{Physics, Simulation};
use std::path::Path;

const PARTICLES: usize = 2000;

fn giant_table() -> std::path::PathBuf {
    std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../examples/giant/giant.txt")
}

fn params(relax: bool) -> RunParameters {
    let relaxation = if relax {
        "[relaxation]\ndamping_time = 1.0\n"
    } else {
        ""
    };
    let toml = format!(
        "[run]\nend_time = 1.0\noutput_interval = 1.0\n\n[sph]\nneighbours = 48\n\n[eos]\nkind = \"ideal\"\ngamma = 1.6666666666666667\n\n[gravity]\nsolver = \"tree\"\ntheta = 0.5\n\n{relaxation}\n[initial]\nkind = \"star\"\nparticles = {PARTICLES}\nmass = 1.0\nradius = 1.0\ncore_mass = 0.2\nprofile = {{ kind = \"table\", path = \"{}\" }}\n", giant_table().display()
    );
    RunParameters::from_toml(&toml, Path::new("giant.toml")).unwrap()
}

/// The centre of mass of gas and core.
fn centre(p: &Particles, pm: &PointMasses) -> [f64; 3] {
    let mut m = 0.0;
    let mut c = [0.0; 3];
    for (mi, x) in p
        .mass
        .iter()
        .chain(&pm.mass)
        .zip(p.position.iter().chain(&pm.position))
    {
        m += mi;
        for k in 0..3 {
            c[k] += mi * x[k];
        }
    }
    c.map(|x| x / m)
}

/// (mass-weighted mean gas ρ within `r_in` of the centre of mass, radius of 90 % of the gas
/// mass, the core's distance from the centre of mass).
fn structure(p: &Particles, pm: &PointMasses, r_in: f64) -> (f64, f64, f64) {
    let c = centre(p, pm);
    let dist = |x: &[f64; 3]| {
        ((x[0] - c[0]).powi(2) + (x[1] - c[1]).powi(2) + (x[2] - c[2]).powi(2)).sqrt()
    };
    let mut by_r: Vec<(f64, usize)> = (0..p.len()).map(|i| (dist(&p.position[i]), i)).collect();
    by_r.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (mut mr, mut m) = (0.0, 0.0);
    for &(r, i) in &by_r {
        if r < r_in {
            mr += p.mass[i] * p.density[i];
            m += p.mass[i];
        }
    }
    let total: f64 = p.mass.iter().sum();
    let mut acc = 0.0;
    let r90 = by_r
        .iter()
        .find(|&&(_, i)| {
            acc += p.mass[i];
            acc >= 0.9 * total
        })
        .unwrap()
        .0;
    (mr / m, r90, dist(&pm.position[0]))
}

fn advance_to(sim: &mut Simulation, end: f64) {
    while sim.time < end * (1.0 - 1e-12) {
        let dt = sim.allowed_dt().min(end - sim.time);
        sim.advance(dt).unwrap();
    }
}

#[test]
fn relaxed_star_with_a_softened_core_holds_its_profile_for_ten_dynamical_times() {
    let relax = params(true);
    let (gas, core) = starsph::setup::initial_state(&relax, Path::new(".")).unwrap();
    assert_eq!(core.len(), 1);
    let spec = match &relax.initial {
        starsph::setup::InitialConditions::Star(s) => s.clone(),
        _ => unreachable!(),
    };
    let core_spec = spec.build(Path::new("."), "initial").unwrap().core.unwrap();
    let r_c = core_spec.radius;
    println!(
        "M_c = {:.5}, r_c = {r_c}, ε = {}",
        core_spec.mass, core_spec.softening
    );
    let t_dyn = 1.0; // √(R³/GM), M = gas + core = 1
    let mut sim =
        Simulation::with_point_masses(Physics::from_params(&relax).unwrap(), gas, core).unwrap();
    // The placed star, with its SPH densities.
    advance_to(&mut sim, 1e-9);
    let placed = structure(&sim.particles, &sim.point_masses, 2.0 * r_c);
    advance_to(&mut sim, 5.0 * t_dyn);
    let relax_steps = sim.step;
    let (mut gas, mut core) = (sim.particles, sim.point_masses);
    gas.velocity.fill([0.0; 3]);
    core.velocity.fill([0.0; 3]);

    let free = params(false);
    let mut sim =
        Simulation::with_point_masses(Physics::from_params(&free).unwrap(), gas, core).unwrap();
    let e0 = sim.diagnostics().total();
    let s0 = structure(&sim.particles, &sim.point_masses, 2.0 * r_c);
    println!(
        "r_c = {r_c:.4}; placed: ρ(<2r_c) = {:.4}, r90 = {:.4}; relaxed ({relax_steps} steps): ρ(<2r_c) = {:.4} ({:+.2} %), r90 = {:.4} ({:+.2} %), core offset {:.2e}",
        placed.0, placed.1, s0.0, 100.0 * (s0.0 / placed.0 - 1.0), s0.1, 100.0 * (s0.1 / placed.1 - 1.0), s0.2
    );
    println!("t/t_dyn | ρ(<2r_c) | r90 | E | core offset");
    println!("0 | {:.4} | {:.4} | {e0:.6} | {:.2e}", s0.0, s0.1, s0.2);
    let mut worst: (f64, f64, f64, f64) = (0.0, 0.0, 0.0, 0.0);
    for k in 1..=10 {
        advance_to(&mut sim, k as f64 * t_dyn);
        let s = structure(&sim.particles, &sim.point_masses, 2.0 * r_c);
        let e = sim.diagnostics().total();
        println!(
            "{k} | {:.4} ({:+.2} %) | {:.4} ({:+.2} %) | {e:.6} ({:+.1e}) | {:.2e}",
            s.0,
            100.0 * (s.0 / s0.0 - 1.0),
            s.1,
            100.0 * (s.1 / s0.1 - 1.0),
            (e - e0) / e0.abs(),
            s.2
        );
        worst = (
            worst.0.max((s.0 / s0.0 - 1.0).abs()),
            worst.1.max((s.1 / s0.1 - 1.0).abs()),
            worst.2.max(((e - e0) / e0).abs()),
            worst.3.max(s.2),
        );
    }
    println!("free run {} steps; worst {worst:?}", sim.step);
    assert!(worst.0 < 0.03, "central density drifted by {}", worst.0);
    assert!(worst.1 < 0.03, "r90 drifted by {}", worst.1);
    assert!(worst.2 < 1e-4, "energy drifted by {}", worst.2);
    assert!(
        worst.3 < 0.05 * r_c,
        "the core left the centre by {}",
        worst.3
    );
}

const TWO_STARS: &str = "[run]\nend_time = 1.0\noutput_interval = 1.0\n\n[sph]\nneighbours = 48\n\n[eos]\nkind = \"ideal\"\ngamma = 1.6666666666666667\n\n[gravity]\nsolver = \"tree\"\ntheta = 0.5\n\n";

/// A collision of two stars with softened cores, each relaxed (`relax_time` > 0) with its core:
/// two point masses, tagged 1 and 2, each within 5 % of r_c of its own gas's centre of mass and at
/// rest in it; gas + cores at rest at the origin. Its gas-only `build` is refused naming the core's
/// key, and so is a binary's star with a core; a disruption of such a star relaxes too.
#[test]
fn a_collision_of_two_stars_with_cores_relaxes_both_cores() {
    let initial = "[initial]\nkind = \"collision\"\nrelax_time = 0.5\nseparation = 3.0\nperiastron = 0.5\nstar = { particles = 400, core_radius = 0.2, profile = { kind = \"polytrope\", n = 1.5 } }\nstar2 = { particles = 300, core_radius = 0.25, profile = { kind = \"polytrope\", n = 1.5 } }\n";
    let run =
        RunParameters::from_toml(&format!("{TWO_STARS}{initial}"), Path::new("c.toml")).unwrap();
    let (gas, cores) = starsph::setup::initial_state(&run, Path::new(".")).unwrap();
    assert_eq!(cores.len(), 2);
    assert_eq!(cores.star, vec![1, 2]);
    let mut p_total = [0.0; 3];
    for (id, r_c) in [(1, 0.2), (2, 0.25)] {
        let pick = |v: &[[f64; 3]]| -> Vec<[f64; 3]> {
            v.iter()
                .zip(&gas.star)
                .filter(|(_, &s)| s == id)
                .map(|(x, _)| *x)
                .collect()
        };
        let mut one = Particles::zeroed(0);
        one.position = pick(&gas.position);
        one.velocity = pick(&gas.velocity);
        one.mass = gas
            .mass
            .iter()
            .zip(&gas.star)
            .filter(|(_, &s)| s == id)
            .map(|(m, _)| *m)
            .collect();
        let m: f64 = one.mass.iter().sum();
        let k = id as usize - 1;
        for c in 0..3 {
            let x = one
                .mass
                .iter()
                .zip(&one.position)
                .map(|(m, x)| m * x[c])
                .sum::<f64>()
                / m;
            let v = one
                .mass
                .iter()
                .zip(&one.velocity)
                .map(|(m, v)| m * v[c])
                .sum::<f64>()
                / m;
            assert!(
                (cores.position[k][c] - x).abs() < 0.05 * r_c,
                "star {id}: core {:?}, gas centre {x}",
                cores.position[k]
            );
            assert!(
                (cores.velocity[k][c] - v).abs() < 1e-9,
                "star {id}: core velocity {:?}",
                cores.velocity[k]
            );
            p_total[c] += m * v + cores.mass[k] * cores.velocity[k][c];
        }
    }
    assert!(
        p_total.iter().all(|p| p.abs() < 1e-12),
        "momentum {p_total:?}"
    );
    match starsph::setup::initial_particles(&run, Path::new(".")) {
        Err(starsph::error::Error::InvalidParameter { name, .. }) => {
            assert_eq!(name, "initial.star.core_radius")
        }
        other => panic!("{other:?}"),
    }
    let binary = "[initial]\nkind = \"binary\"\nrelax_time = 0.5\nseparation = 3.0\nstar = { particles = 400, core_radius = 0.2, profile = { kind = \"polytrope\", n = 1.5 } }\n";
    let run = RunParameters::from_toml(&format!("{TWO_STARS}{binary}"), Path::new("b.toml"));
    match run.and_then(|r| starsph::setup::initial_state(&r, Path::new(".")).map(|_| ())) {
        Err(starsph::error::Error::InvalidParameter { name, message }) => {
            assert_eq!(name, "initial.star.core_radius", "{message}")
        }
        other => panic!("{other:?}"),
    }
    let tde = "[initial]\nkind = \"disruption\"\nbeta = 1.0\nrelax_time = 0.5\npoint_mass = { mass = 1000.0 }\nstar = { particles = 400, core_radius = 0.2, profile = { kind = \"polytrope\", n = 1.5 } }\n";
    let run = RunParameters::from_toml(&format!("{TWO_STARS}{tde}"), Path::new("d.toml")).unwrap();
    let (gas, points) = starsph::setup::initial_state(&run, Path::new(".")).unwrap();
    assert!(!gas.is_empty());
    assert_eq!(points.len(), 2, "the core and the disrupting point mass");
}
