//! The Gresho–Chan vortex (examples/gresho/gresho.toml; Gresho & Chan 1990; Liska & Wendroff 2003;
//! Springel 2010; docs/VALIDATION.md): a steady rotating flow, so the exact solution at t = 1 is
//! the initial profile. Measures L1(v_φ) = mean over the particles with r < 0.5 of
//! |v_φ,i − v_φ,exact(r_i)| and pins it at the shipped resolution (32 sc cells across x); checks
//! momentum to round-off and the total energy drift. The ignored test runs 64 cells across x and
//! asserts a lower L1.

use starsph::io::sph;
use starsph::params::{InitialSection, RunParameters};
use starsph::setup::vortex::gresho_velocity;
use starsph::simulation::{run, snapshot_name, RunSummary};
use std::path::PathBuf;

fn example() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../examples/gresho/gresho.toml")
}

/// L1(v_φ) at the end of a run, with its summary and wall time.
struct Outcome {
    l1: f64,
    summary: RunSummary,
    particles: usize,
    momentum_scale: f64,
}

/// Runs the example at `resolution` cells per unit length (the z edge kept at 4 cells) and
/// measures L1(v_φ) of the last snapshot against the initial profile.
fn run_at(resolution: usize, formulation: Option<starsph::hydro::Formulation>) -> Outcome {
    let mut params = RunParameters::read(&example()).unwrap();
    if formulation.is_some() {
        params.sph.formulation = formulation;
    }
    let InitialSection::Gresho(g) = &mut params.initial else {
        panic!("not a Gresho example")
    };
    g.resolution = resolution;
    let half_z = 2.0 / resolution as f64;
    params.boundary.lo.as_mut().unwrap()[2] = -half_z;
    params.boundary.hi.as_mut().unwrap()[2] = half_z;
    let out = std::env::temp_dir().join(format!(
        "starsph-gresho-{resolution}-{}-{}",
        formulation.map_or("shipped".to_string(), |f| f.to_string()),
        std::process::id()
    ));
    let start = std::time::Instant::now();
    let summary = run(
        &params,
        example().parent().unwrap(),
        &out,
        &Default::default(),
        |_, _| {},
    )
    .unwrap();
    let wall = start.elapsed().as_secs_f64();
    let snap = sph::read(&out.join(snapshot_name(summary.snapshots - 1))).unwrap();
    std::fs::remove_dir_all(&out).unwrap();
    assert!((snap.header.t - 1.0).abs() < 1e-12);
    let p = &snap.particles;
    let (mut sum, mut count) = (0.0, 0usize);
    for (x, v) in p.position.iter().zip(&p.velocity) {
        let r = x[0].hypot(x[1]);
        if r < 0.5 && r > 0.0 {
            let v_phi = (-x[1] * v[0] + x[0] * v[1]) / r;
            sum += (v_phi - gresho_velocity(r)).abs();
            count += 1;
        }
    }
    let l1 = sum / count as f64;
    let momentum_scale: f64 = (0..p.len())
        .map(|i| p.mass[i] * p.velocity[i].iter().map(|c| c * c).sum::<f64>().sqrt())
        .sum();
    println!(
        "resolution {resolution}: {} particles, {} steps, {wall:.1} s; L1(v_φ) = {l1:.5} over {count} particles with r < 0.5; \
         energy drift {:.3e} (E {:.7} → {:.7}), u floored {} times, momentum {:?} (scale {momentum_scale:.4})",
        p.len(),
        summary.steps,
        summary.energy_drift(),
        summary.first.total(),
        summary.last.total(),
        summary.floored,
        summary.last.momentum,
    );
    Outcome {
        l1,
        summary,
        particles: p.len(),
        momentum_scale,
    }
}

#[test]
fn gresho_vortex_stays_steady() {
    steady(None);
}

/// The same checks in the grad-h formulation (the shipped example runs gather-scatter).
#[test]
fn gresho_vortex_stays_steady_grad_h() {
    steady(Some(starsph::hydro::Formulation::GradH));
}

fn steady(formulation: Option<starsph::hydro::Formulation>) {
    let o = run_at(32, formulation);
    assert_eq!(o.particles, 32 * 32 * 4);
    assert!(
        o.l1 <= 1.1 * L1_32,
        "L1(v_φ) = {} above 1.1 × the measured {L1_32}",
        o.l1
    );
    assert!(
        o.summary.floored == 0,
        "u floored {} times",
        o.summary.floored
    );
    assert!(
        o.summary.energy_drift().abs() < ENERGY_DRIFT_BOUND,
        "energy drift {}",
        o.summary.energy_drift()
    );
    assert!(
        o.summary
            .last
            .momentum
            .iter()
            .all(|&q| q.abs() <= 1e-12 * o.momentum_scale),
        "{:?} vs scale {}",
        o.summary.last.momentum,
        o.momentum_scale
    );
}

/// Twice the resolution (64 cells across x, 16 384 particles): L1(v_φ) falls (measured 0.13921).
#[test]
#[ignore = "about 8 minutes on 2 cores (release); run with --ignored"]
fn gresho_vortex_converges() {
    let o = run_at(64, None);
    assert!(
        o.l1 < L1_32,
        "L1(v_φ) at 64 cells {} not below the 32-cell {L1_32}",
        o.l1
    );
    assert!(
        o.summary.energy_drift().abs() < ENERGY_DRIFT_BOUND,
        "energy drift {}",
        o.summary.energy_drift()
    );
}

/// L1(v_φ) measured at 32 cells with the default own-pressure energy equation (0.18870;
/// examples/gresho/README.md; the symmetric energy equation gave 0.16698).
const L1_32: f64 = 0.18870;
/// About twice the measured drift at 32 cells (+2.75·10⁻⁵).
const ENERGY_DRIFT_BOUND: f64 = 6e-5;

/// Out-of-range values in the example's `[initial]` and `[boundary]` name their key.
#[test]
fn gresho_parameters_name_the_key() {
    let text = std::fs::read_to_string(example()).unwrap();
    for (from, to, key) in [
        ("resolution = 32", "resolution = 0", "initial.resolution"),
        (
            "lattice = \"sc\"",
            "lattice = \"diamond\"",
            "initial.lattice",
        ),
        ("density = 1.0", "density = -1.0", "initial.density"),
        (
            "background_pressure = 5.0",
            "background_pressure = nan",
            "initial.background_pressure",
        ),
        (
            "periodic = [true, true, true]",
            "periodic = [true, true, false]",
            "boundary.periodic",
        ),
    ] {
        assert!(text.contains(from), "{from}");
        match RunParameters::from_toml(&text.replace(from, to), &example()) {
            Err(starsph::Error::InvalidParameter { name, .. }) => assert_eq!(name, key, "{to}"),
            other => panic!("{to}: {other:?}"),
        }
    }
}
