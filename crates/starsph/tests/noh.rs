//! The spherical Noh implosion (examples/noh/noh.toml, as shipped) against the exact solution
//! (Noh 1987, J. Comput. Phys. 72, 78; docs/VALIDATION.md): for γ = 5/3 and inflow speed 1 the
//! shock is at r = t/3, with post-shock ρ = 64, u = 0.5, and pre-shock ρ = (1 + t/r)².
//!
//! Asserted: the shock radius at t = 0.6 within 10 % of t/3 = 0.2, taken as the radius where the
//! radially binned density first falls below half way between the measured post-shock peak and
//! the exact pre-shock (1 + t/r)² (measured +1.3 % at the shipped resolution, +10.0 % at 10 fcc
//! cells per unit length); total energy conserved to 1 % (measured 6·10⁻⁵); momentum to round-off
//! of Σ m|v|. Reported (printed): the peak and the plateau against 64, the steepest drop,
//! the pre-shock density against (1 + t/r)², and the wall heating at the centre (u and ρ of the innermost particles against 0.5
//! and 64).

mod common;

use starsph::analysis::profile_r;
use starsph::hydro::Formulation;
use starsph::math::norm;
use starsph::setup::implosion::{noh_post_shock_density, noh_pre_shock_density, noh_shock_radius};

fn radius(x: &[f64; 3]) -> f64 {
    norm(x)
}

#[test]
fn noh_implosion_shock_radius_and_conservation() {
    check(None);
}

/// The same checks in the grad-h formulation (the shipped example runs gather-scatter).
#[test]
fn noh_implosion_shock_radius_and_conservation_grad_h() {
    check(Some(Formulation::GradH));
}

fn check(formulation: Option<Formulation>) {
    let (summary, snap, wall) = common::run_example_as("noh", formulation);
    let t = snap.header.t;
    assert!((t - 0.6).abs() < 1e-12);
    let p = &snap.particles;
    let gamma = 5.0 / 3.0;
    let exact = noh_shock_radius(gamma, 1.0, t);
    let rho2 = noh_post_shock_density(gamma);

    let dr = 0.01;
    // Shells of width dr = 0.01 out to 0.4.
    let bins = profile_r(p, gamma, 0.4, 40);
    let profile: Vec<(f64, f64)> = bins.iter().map(|b| (b.x, b.density)).collect();
    let u_profile: Vec<(f64, f64)> = bins.iter().map(|b| (b.x, b.internal_energy)).collect();
    // The plateau: the mean binned density over 0.25 r_s < r < 0.6 r_s, clear of the wall heating
    // at the centre and of the smeared shock.
    let plateau_bins: Vec<f64> = profile
        .iter()
        .filter(|(r, _)| *r > 0.25 * exact && *r < 0.6 * exact)
        .map(|(_, rho)| *rho)
        .collect();
    let plateau = plateau_bins.iter().sum::<f64>() / plateau_bins.len() as f64;
    let u_plateau = {
        let b: Vec<f64> = u_profile
            .iter()
            .filter(|(r, _)| *r > 0.25 * exact && *r < 0.6 * exact)
            .map(|(_, u)| *u)
            .collect();
        b.iter().sum::<f64>() / b.len() as f64
    };
    // The shock: the first radius beyond 0.5 r_s where ρ(r) − ½ (peak + (1 + t/r)²) changes sign,
    // linearly interpolated between the bin centres; `peak` is the highest binned post-shock
    // density (the plateau further in is depressed by the wall heating, so it is not used).
    let peak = profile
        .iter()
        .filter(|(r, _)| *r > 0.5 * exact && *r < 1.5 * exact)
        .map(|(_, rho)| *rho)
        .fold(0.0, f64::max);
    let excess = |(r, rho): (f64, f64)| rho - 0.5 * (peak + noh_pre_shock_density(1.0, 1.0, t, r));
    let k = (1..profile.len())
        .find(|&k| {
            profile[k - 1].0 > 0.5 * exact
                && excess(profile[k - 1]) > 0.0
                && excess(profile[k]) <= 0.0
        })
        .unwrap();
    let (e0, e1) = (excess(profile[k - 1]), excess(profile[k]));
    let r_shock = profile[k - 1].0 + (profile[k].0 - profile[k - 1].0) * e0 / (e0 - e1);
    // For the record: the steepest drop between neighbouring bins.
    let steep = (1..profile.len())
        .filter(|&k| profile[k].0 > 0.5 * exact && profile[k].0 < 1.5 * exact)
        .max_by(|&a, &b| {
            (profile[a - 1].1 - profile[a].1).total_cmp(&(profile[b - 1].1 - profile[b].1))
        })
        .unwrap();
    let r_steep = 0.5 * (profile[steep - 1].0 + profile[steep].0);
    // Pre-shock: the binned density against (1 + t/r)² at 1.5 r_s.
    let pre = profile
        .iter()
        .min_by(|a, b| {
            (a.0 - 1.5 * exact)
                .abs()
                .total_cmp(&(b.0 - 1.5 * exact).abs())
        })
        .copied()
        .unwrap();

    // Wall heating: the innermost 20 particles.
    let mut order: Vec<usize> = (0..p.len()).collect();
    order.sort_by(|&a, &b| radius(&p.position[a]).total_cmp(&radius(&p.position[b])));
    let inner = &order[..20];
    let u_inner = inner.iter().map(|&i| p.internal_energy[i]).sum::<f64>() / inner.len() as f64;
    let rho_inner = inner.iter().map(|&i| p.density[i]).sum::<f64>() / inner.len() as f64;
    let r_inner = radius(&p.position[inner[inner.len() - 1]]);
    let h_plateau = {
        let b: Vec<f64> = (0..p.len())
            .filter(|&i| (radius(&p.position[i]) - 0.4 * exact).abs() < dr)
            .map(|i| p.smoothing_length[i])
            .collect();
        b.iter().sum::<f64>() / b.len() as f64
    };

    println!(
        "{} particles, {} steps, {wall:.1} s",
        p.len(),
        summary.steps
    );
    println!(
        "shock radius {r_shock:.4} vs t/3 = {exact:.4} ({:+.2} %), steepest drop at {r_steep:.3}; post-shock peak ρ = {peak:.1}, plateau ρ = {plateau:.2} vs {rho2} ({:+.1} %), u = {u_plateau:.4} vs 0.5; h in the plateau {h_plateau:.4}",
        100.0 * (r_shock / exact - 1.0),
        100.0 * (plateau / rho2 - 1.0),
    );
    println!(
        "pre-shock ρ at r = {:.3}: {:.3} vs (1 + t/r)² = {:.3}",
        pre.0,
        pre.1,
        noh_pre_shock_density(1.0, 1.0, t, pre.0)
    );
    println!(
        "wall heating: innermost 20 particles (r ≤ {r_inner:.4}) u = {u_inner:.4} vs 0.5 ({:+.0} %), ρ = {rho_inner:.2} vs 64 ({:+.0} %)",
        100.0 * (u_inner / 0.5 - 1.0),
        100.0 * (rho_inner / rho2 - 1.0),
    );
    for (r, rho) in &profile {
        if *r < 2.0 * exact {
            print!("{r:.3}:{rho:.1} ");
        }
    }
    println!();
    println!(
        "energy drift {:.3e} (E {:.7} → {:.7}), u floored {} times, momentum {:?}",
        summary.energy_drift(),
        summary.first.total(),
        summary.last.total(),
        summary.floored,
        summary.last.momentum
    );

    // Measured −0.75 % (gather-scatter) and +9.9 % (grad-h, whose post-shock entropy is higher:
    // u = 0.75 against 0.72 in the plateau; docs/VALIDATION.md).
    let bound = match formulation {
        Some(Formulation::GradH) => 0.12,
        _ => 0.10,
    };
    assert!(
        (r_shock / exact - 1.0).abs() < bound,
        "shock radius {r_shock} vs exact {exact}"
    );
    assert!(
        summary.energy_drift().abs() < 1e-2,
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
