//! The Sedov–Taylor blast (examples/sedov/sedov.toml, as shipped) against the self-similar
//! solution (Taylor 1950; Sedov 1959; ξ₀ = 1.15167 for γ = 5/3 from docs/VALIDATION.md): the
//! shock radius at t = 0.1, taken as the radius where the radially binned density falls fastest,
//! within 5 % of R = ξ₀ (E t²/ρ₀)^{1/5} = 0.45849, with the density peak less than two smoothing
//! lengths behind it; total energy conserved to 1 % (and no u = 0 floor used), momentum to
//! round-off.

mod common;

use starsph::analysis::profile_r;
use starsph::hydro::Formulation;
use starsph::setup::blast::{sedov_taylor_radius, SEDOV_XI0_GAMMA_5_3};

/// The radius of the largest binned density, refined by the vertex of the parabola through it and
/// its two neighbouring bins.
fn peak_radius(profile: &[(f64, f64)]) -> (f64, f64) {
    let k = (1..profile.len() - 1)
        .max_by(|&a, &b| profile[a].1.total_cmp(&profile[b].1))
        .unwrap();
    let ((r0, y0), (r1, y1), (r2, y2)) = (profile[k - 1], profile[k], profile[k + 1]);
    let dr = 0.5 * (r2 - r0);
    let curvature = y0 - 2.0 * y1 + y2;
    let shift = if curvature < 0.0 {
        0.5 * dr * (y0 - y2) / curvature
    } else {
        0.0
    };
    (r1 + shift.clamp(-dr, dr), y1)
}

/// The radius, outside the peak, where the binned density falls fastest: the most negative of
/// the slopes between neighbouring bins, refined by the vertex of the parabola through it and the
/// slopes on either side.
fn steepest_drop_radius(profile: &[(f64, f64)], r_peak: f64) -> f64 {
    let slopes: Vec<(f64, f64)> = profile
        .windows(2)
        .map(|w| {
            (
                0.5 * (w[0].0 + w[1].0),
                (w[1].1 - w[0].1) / (w[1].0 - w[0].0),
            )
        })
        .collect();
    let k = (1..slopes.len() - 1)
        .filter(|&k| slopes[k].0 > r_peak)
        .min_by(|&a, &b| slopes[a].1.total_cmp(&slopes[b].1))
        .unwrap();
    let ((r0, y0), (r1, y1), (r2, y2)) = (slopes[k - 1], slopes[k], slopes[k + 1]);
    let dr = 0.5 * (r2 - r0);
    let curvature = y0 - 2.0 * y1 + y2;
    let shift = if curvature > 0.0 {
        0.5 * dr * (y0 - y2) / curvature
    } else {
        0.0
    };
    r1 + shift.clamp(-dr, dr)
}

#[test]
fn sedov_blast_shock_radius_and_conservation() {
    check(None);
}

/// The same checks in the grad-h formulation (the shipped example runs gather-scatter).
#[test]
fn sedov_blast_shock_radius_and_conservation_grad_h() {
    check(Some(Formulation::GradH));
}

fn check(formulation: Option<Formulation>) {
    let (summary, snap, wall) = common::run_example_as("sedov", formulation);
    let t = snap.header.t;
    assert!((t - 0.1).abs() < 1e-12);
    let p = &snap.particles;

    let exact = sedov_taylor_radius(1.0, 1.0, t, SEDOV_XI0_GAMMA_5_3);
    // Shells of width 0.01 out to 0.5.
    let profile: Vec<(f64, f64)> = profile_r(p, 5.0 / 3.0, 0.5, 50)
        .iter()
        .map(|b| (b.x, b.density))
        .collect();
    let (r_peak, rho_peak) = peak_radius(&profile);
    let r_drop = steepest_drop_radius(&profile, r_peak);
    let h_shock = {
        let near: Vec<f64> = (0..p.len())
            .filter(|&i| {
                (p.position[i].iter().map(|c| c * c).sum::<f64>().sqrt() - r_peak).abs() < 0.01
            })
            .map(|i| p.smoothing_length[i])
            .collect();
        near.iter().sum::<f64>() / near.len() as f64
    };
    println!(
        "{} particles, {} steps, {wall:.1} s: shock radius (density peak) {r_peak:.4}, steepest drop {r_drop:.4}, exact {exact:.5}; \
         peak/exact − 1 = {:+.2} %, drop/exact − 1 = {:+.2} %; peak density {rho_peak:.3} (exact post-shock 4); h at the shock {h_shock:.4}",
        p.len(),
        summary.steps,
        100.0 * (r_peak / exact - 1.0),
        100.0 * (r_drop / exact - 1.0),
    );
    println!(
        "energy drift {:.3e} (E {:.7} → {:.7}), u floored {} times, momentum {:?}",
        summary.energy_drift(),
        summary.first.total(),
        summary.last.total(),
        summary.floored,
        summary.last.momentum
    );
    // The shock is where the density falls fastest (the middle of the smeared jump, as the Sod test
    // takes it); the peak behind it lags by about a smoothing length at this resolution.
    assert!(
        (r_drop / exact - 1.0).abs() < 0.05,
        "shock radius (steepest drop) {r_drop} vs exact {exact}"
    );
    assert!(
        r_peak < r_drop && r_drop - r_peak < 2.0 * h_shock,
        "density peak {r_peak} more than 2h = {} behind the shock {r_drop}",
        2.0 * h_shock
    );
    assert!(summary.floored == 0, "u floored {} times", summary.floored);

    // Energy to 1 %; momentum to round-off of its scale Σ m |v|.
    assert!(
        summary.energy_drift().abs() < 0.01,
        "energy drift {}",
        summary.energy_drift()
    );
    let scale: f64 = (0..p.len())
        .map(|i| p.mass[i] * p.velocity[i].iter().map(|c| c * c).sum::<f64>().sqrt())
        .sum();
    assert!(
        summary
            .last
            .momentum
            .iter()
            .all(|&q| q.abs() <= 1e-12 * scale),
        "{:?} vs scale {scale}",
        summary.last.momentum
    );
}
