//! A stellar collision (examples/collision/collision.toml at a lower resolution: 800 particles
//! per star, 2 t_dyn of relaxation, to t = 7): two n = 1.5 polytropes on a parabolic orbit with
//! periastron 0.25 R. Asserted: bound.csv accounts for the whole mass at every snapshot (the
//! remnants plus the ejecta, to round-off), starts with each star bound to itself and nothing
//! ejected; the cores (followed by particle identity, `starsph::remnants`) pass periastron once
//! near t ≈ 1.9 (first contact at t ≈ 1.5) closer than 1 R; the bound mass follows the merger
//! flag of remnants.csv: two remnants of at least 0.3 of the mass each while the cores are apart,
//! one of at least 85 % once merged (measured at this resolution: not merged by t = 7, the cores
//! 1.38 R apart after an apocentre of 1.75 R at t ≈ 5.2; 0.94 and 0.99 bound, 0.070 ejected);
//! total energy conserved to 2.5 % (measured 1.20 % here, 0.5 % with the example's 2 000
//! particles per star to t = 8: the softened potential changes with h, which no force term
//! accounts for — see docs/VALIDATION.md; the u ≥ 0 floor creates only 4·10⁻⁵); momentum within
//! the tree's error, |Σ m v| ≤ 10⁻³ Σ m |v|. And a start separation at which the stars overlap is
//! an error naming `initial.separation`, with nothing written.

use starsph::params::{InitialSection, RunParameters};
use starsph::simulation::run;
use std::path::PathBuf;

fn example() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../examples/collision/collision.toml")
}

fn small(mut params: RunParameters) -> RunParameters {
    params.run.end_time = 7.0;
    params.run.output_interval = 1.0;
    if let InitialSection::Collision(c) = &mut params.initial {
        c.star.particles = 800;
        c.relax_time = 2.0;
    }
    params
}

#[test]
fn parabolic_collision_passes_periastron_and_accounts_for_the_mass() {
    let params = small(RunParameters::read(&example()).unwrap());
    let out = std::env::temp_dir().join(format!("starsph-collision-{}", std::process::id()));
    let summary = run(
        &params,
        example().parent().unwrap(),
        &out,
        &Default::default(),
        |_, _| {},
    )
    .unwrap();
    let bound = std::fs::read_to_string(out.join("bound.csv")).unwrap();
    let remnants = std::fs::read_to_string(out.join("remnants.csv")).unwrap();
    std::fs::remove_dir_all(&out).unwrap();
    assert_eq!(
        bound.lines().next().unwrap(),
        "t,bound_star1,bound_star2,ejected"
    );
    let rows: Vec<Vec<f64>> = bound
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), summary.snapshots);
    let total = rows[0][1] + rows[0][2] + rows[0][3];
    assert!((total - 2.0).abs() < 1e-9, "two stars of mass 1: {total}");
    assert!(
        (rows[0][1] - 1.0).abs() < 1e-9 && (rows[0][2] - 1.0).abs() < 1e-9 && rows[0][3] == 0.0,
        "{:?}",
        rows[0]
    );
    for r in &rows {
        println!(
            "t = {:.1}: bound to star 1 {:.4}, to star 2 {:.4}, ejected {:.4}",
            r[0], r[1], r[2], r[3]
        );
        assert!((r[1] + r[2] + r[3] - total).abs() < 1e-9 * total, "{r:?}");
    }
    // The first passage: one periastron near t ≈ 1.9, the cores closer than 1 R.
    let first = summary.events[0]
        .periastra
        .first()
        .expect("a periastron passage");
    println!("events {:?}", summary.events);
    assert!(
        first.time > 1.6 && first.time < 2.2 && first.separation < 1.0,
        "{first:?}"
    );
    // The bound mass follows the merger flag (the last column of remnants.csv).
    let header: Vec<&str> = remnants.lines().next().unwrap().split(',').collect();
    assert_eq!(header.last(), Some(&"merged_1_2"));
    for (line, r) in remnants.lines().skip(1).zip(&rows) {
        let merged = line.rsplit(',').next().unwrap() == "1";
        let (big, small) = (r[1].max(r[2]), r[1].min(r[2]));
        if merged {
            assert!(big >= 0.85 * total && small == 0.0, "merged: {r:?}");
        } else {
            assert!(small >= 0.3 * total, "two remnants: {r:?}");
        }
    }
    println!(
        "energy drift {:.3e}, momentum {:?}",
        summary.energy_drift(),
        summary.last.momentum
    );
    assert!(
        summary.energy_drift().abs() < 0.025,
        "energy drift {}",
        summary.energy_drift()
    );
    // Σ m|v| at the start: two unit masses at equal and opposite speeds v, E_kin = v².
    let scale = 2.0 * summary.first.kinetic.sqrt();
    assert!(
        summary.last.momentum.iter().all(|p| p.abs() < 1e-3 * scale),
        "{:?} vs {scale}",
        summary.last.momentum
    );
}

#[test]
fn overlapping_start_is_an_error_naming_the_separation() {
    let mut params = small(RunParameters::read(&example()).unwrap());
    if let InitialSection::Collision(c) = &mut params.initial {
        c.separation = 1.5;
        c.relax_time = 0.0;
    }
    let out =
        std::env::temp_dir().join(format!("starsph-collision-overlap-{}", std::process::id()));
    match run(
        &params,
        example().parent().unwrap(),
        &out,
        &Default::default(),
        |_, _| {},
    ) {
        Err(starsph::Error::InvalidParameter { name, .. }) => {
            assert_eq!(name, "initial.separation")
        }
        other => panic!("{other:?}"),
    }
    assert!(!out.exists(), "nothing may be written");
}
