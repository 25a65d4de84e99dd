//! The Evrard (1988) collapse (examples/evrard/evrard.toml as shipped, run through the bounce to
//! t = 1.25 instead of 3; the largest energy error comes at t ≈ 1.0–1.2) against docs/VALIDATION.md: E_pot = −2/3 GM²/R and E_th = 0.05 at the
//! start (E_pot within 1 %: the softening and the lattice's discreteness at 12 232 particles make it
//! −0.664), total energy conserved to 1 % at every step through the bounce (the softening lengths
//! change with the density, and the softened potential has no correction term for that: measured
//! largest drift 0.81 % at this resolution, 1.3 % at 5 578 particles), and the kinetic energy
//! peaking near t ≈ 0.9 (measured 0.881; asserted within [0.8, 1.0]).

use starsph::params::RunParameters;
use starsph::setup::collapse::evrard_potential_energy;
use starsph::simulation::run;
use std::path::PathBuf;

fn example() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../examples/evrard/evrard.toml")
}

/// The shipped run: grad-h (the default with self-gravity), energy kept to 10⁻³ through the
/// bounce (2.3·10⁻⁴ measured).
#[test]
fn evrard_collapse_conserves_energy_through_the_bounce() {
    check(None, 1e-3);
}

/// The gather-scatter formulation: its energy error through the bounce is larger, that of the
/// softening without ζ terms (0.81 % measured; docs/VALIDATION.md).
#[test]
fn evrard_collapse_gather_scatter() {
    check(Some(starsph::hydro::Formulation::GatherScatter), 0.015);
}

fn check(formulation: Option<starsph::hydro::Formulation>, bound_on_error: f64) {
    let mut params = RunParameters::read(&example()).unwrap();
    params.run.end_time = 1.25;
    if formulation.is_some() {
        params.sph.formulation = formulation;
    }
    let out = std::env::temp_dir().join(format!(
        "starsph-evrard-{}-{}",
        formulation.map_or("shipped".to_string(), |f| f.to_string()),
        std::process::id()
    ));
    let summary = run(
        &params,
        example().parent().unwrap(),
        &out,
        &Default::default(),
        |_, _| {},
    )
    .unwrap();
    let csv = std::fs::read_to_string(out.join("energy.csv")).unwrap();
    let bound = std::fs::read_to_string(out.join("bound.csv")).unwrap();
    std::fs::remove_dir_all(&out).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let rows: Vec<Vec<f64>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    let (t, ekin, eint, epot, etot) =
        (col("t"), col("ekin"), col("eint"), col("epot"), col("etot"));
    let e0 = rows[0][etot];
    let worst = rows
        .iter()
        .map(|r| (r[etot] - e0).abs() / e0.abs())
        .fold(0.0, f64::max);
    let peak = rows
        .iter()
        .max_by(|a, b| a[ekin].total_cmp(&b[ekin]))
        .unwrap();
    println!(
        "{} steps; E_pot(0) = {:.5} (exact −2/3), E_th(0) = {:.5}, E(0) = {e0:.5}; largest |ΔE|/|E| = {worst:.3e}, at the end {:.3e}; peak E_kin {:.4} at t = {:.3}",
        summary.steps,
        rows[0][epot],
        rows[0][eint],
        summary.energy_drift(),
        peak[ekin],
        peak[t]
    );
    let exact = evrard_potential_energy(1.0, 1.0, 1.0);
    assert!(
        (rows[0][epot] / exact - 1.0).abs() < 0.01,
        "E_pot(0) = {} vs {exact}",
        rows[0][epot]
    );
    assert!((rows[0][eint] - 0.05).abs() < 1e-12);
    assert!(worst < bound_on_error, "largest energy drift {worst}");
    assert!(
        peak[t] > 0.8 && peak[t] < 1.0,
        "kinetic energy peaks at t = {}",
        peak[t]
    );
    assert!(
        peak[ekin] > 0.3,
        "the collapse converts a good part of E_pot: peak E_kin = {}",
        peak[ekin]
    );
    // bound.csv: everything stays bound to the one remnant, to round-off of the total mass.
    let last: Vec<f64> = bound
        .lines()
        .last()
        .unwrap()
        .split(',')
        .map(|v| v.parse().unwrap())
        .collect();
    assert!((last[1] + last[2] - 1.0).abs() < 1e-9, "{last:?}");
}
