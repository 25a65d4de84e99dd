//! The Sod shock tube (examples/sod/sod.toml, as shipped) against the exact Riemann solution
//! (docs/VALIDATION.md; `starsph::exact`): wave positions within two smoothing lengths, plateau
//! density and pressure within 5 %, and the L1 errors of ρ, v, P pinned so that a regression fails.
//! The figures at two resolutions are in docs/VALIDATION.md.

use starsph::exact::{Primitive, RiemannProblem};
use starsph::io::sph;
use starsph::params::RunParameters;
use starsph::simulation::{run, snapshot_name};
use std::path::PathBuf;

fn example() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../examples/sod/sod.toml")
}

/// Mean of `q` over particles with x in [a, b).
fn mean(x: &[f64], q: &[f64], a: f64, b: f64) -> f64 {
    let (s, n) = x
        .iter()
        .zip(q)
        .filter(|(&xi, _)| xi >= a && xi < b)
        .fold((0.0, 0usize), |(s, n), (_, &v)| (s + v, n + 1));
    s / n as f64
}

/// First x (scanning bins of width `dx` from `a` towards `b`, skipping empty ones: the particles
/// sit on lattice planes) where the binned mean of `q` crosses `level`, by linear interpolation
/// between bin centres.
fn crossing(x: &[f64], q: &[f64], a: f64, b: f64, dx: f64, level: f64) -> f64 {
    let bins = ((b - a) / dx).round() as usize;
    let mut prev: Option<(f64, f64)> = None;
    for k in 0..bins {
        let cur = mean(x, q, a + k as f64 * dx, a + (k + 1) as f64 * dx);
        if cur.is_nan() {
            continue;
        }
        let xc = a + (k as f64 + 0.5) * dx;
        if let Some((xp, vp)) = prev {
            if (vp - level) * (cur - level) <= 0.0 && vp != cur {
                return xp + (xc - xp) * (level - vp) / (cur - vp);
            }
        }
        prev = Some((xc, cur));
    }
    f64::NAN
}

#[test]
fn sod_tube_matches_the_exact_solution() {
    let params = RunParameters::read(&example()).unwrap();
    let l1 = check_sod(&params, "shipped");
    // Pinned at the measured values (+10 %) of the shipped resolution; see docs/VALIDATION.md.
    let pinned = [PIN_RHO, PIN_V, PIN_P];
    for k in 0..3 {
        assert!(
            l1[k] <= 1.1 * pinned[k],
            "L1[{k}] = {} regressed (pinned {})",
            l1[k],
            pinned[k]
        );
    }
}

/// The same checks in the grad-h formulation (the shipped example runs gather-scatter).
#[test]
fn sod_tube_matches_the_exact_solution_grad_h() {
    let mut params = RunParameters::read(&example()).unwrap();
    params.sph.formulation = Some(starsph::hydro::Formulation::GradH);
    let l1 = check_sod(&params, "grad-h");
    let pinned = [PIN_RHO, PIN_V, PIN_P];
    for k in 0..3 {
        assert!(
            l1[k] <= 1.1 * pinned[k],
            "L1[{k}] = {} regressed (pinned {})",
            l1[k],
            pinned[k]
        );
    }
}

/// The second resolution of docs/VALIDATION.md (8× the particles, ~5 min):
/// `cargo test --release -p starsph --test sod -- --ignored --nocapture`.
#[test]
#[ignore]
fn sod_tube_at_double_resolution() {
    let mut params = RunParameters::read(&example()).unwrap();
    if let starsph::params::InitialSection::ShockTube(tube) = &mut params.initial {
        tube.resolution *= 2;
    }
    let l1 = check_sod(&params, "double");
    let pinned = [PIN_RHO, PIN_V, PIN_P];
    for k in 0..3 {
        assert!(
            l1[k] < pinned[k],
            "L1[{k}] = {} does not fall with resolution (shipped {})",
            l1[k],
            pinned[k]
        );
    }
}

/// Runs `params`, checks positions, plateaus and conservation, and returns the L1 errors of ρ, v, P.
fn check_sod(params: &RunParameters, tag: &str) -> [f64; 3] {
    let out = std::env::temp_dir().join(format!("starsph-sod-{tag}-{}", std::process::id()));
    let summary = run(
        params,
        example().parent().unwrap(),
        &out,
        &Default::default(),
        |_, _| {},
    )
    .unwrap();
    let snap = sph::read(&out.join(snapshot_name(summary.snapshots - 1))).unwrap();
    std::fs::remove_dir_all(&out).unwrap();
    let t = snap.header.t;
    assert!((t - 0.2).abs() < 1e-12);
    let p = &snap.particles;
    let gamma = 1.4;
    let x: Vec<f64> = p.position.iter().map(|q| q[0]).collect();
    let rho = &p.density;
    let v: Vec<f64> = p.velocity.iter().map(|q| q[0]).collect();
    let pres: Vec<f64> = (0..p.len())
        .map(|i| (gamma - 1.0) * rho[i] * p.internal_energy[i])
        .collect();
    let h = &p.smoothing_length;

    let exact = RiemannProblem::new(
        Primitive {
            density: 1.0,
            velocity: 0.0,
            pressure: 1.0,
        },
        Primitive {
            density: 0.125,
            velocity: 0.0,
            pressure: 0.1,
        },
        gamma,
    )
    .unwrap();
    let w = exact.wave_speeds();
    let at = |xi: f64| 0.5 + t * xi;
    let (head, tail, contact, shock) =
        (at(w.left_head), at(w.left_tail), at(w.contact), at(w.right));
    let rho_l = exact.sample((0.5 * (tail + contact) - 0.5) / t).density;
    let rho_r = exact.sample((0.5 * (contact + shock) - 0.5) / t).density;

    // Wave positions from the binned density: the rarefaction head where ρ has fallen by 5 % of
    // the jump across the fan, the contact and the shock at the middle of their jumps. Each must be
    // within two local smoothing lengths of the exact one.
    let dx = 0.01;
    let h_at = |xc: f64| mean(&x, h, xc - 0.02, xc + 0.02);
    // The undisturbed left state as the lattice sums it (an fcc lattice's summed density is a
    // fraction of a per cent off, VALIDATION.md), measured far from the fan.
    let rho_far = mean(&x, rho, 0.0, 0.15);
    let m_head = crossing(&x, rho, 0.1, 0.5, dx, rho_far - 0.05 * (rho_far - rho_l));
    let m_contact = crossing(&x, rho, tail + 0.05, shock, dx, 0.5 * (rho_l + rho_r));
    let m_shock = crossing(&x, rho, contact + 0.05, 1.05, dx, 0.5 * (rho_r + 0.125));
    println!("positions measured / exact / 2h: head {m_head:.4} / {head:.4} / {:.4}, contact {m_contact:.4} / {contact:.4} / {:.4}, shock {m_shock:.4} / {shock:.4} / {:.4}", 2.0 * h_at(head), 2.0 * h_at(contact), 2.0 * h_at(shock));
    assert!(
        (m_head - head).abs() < 2.0 * h_at(head),
        "head {m_head} vs {head}"
    );
    assert!(
        (m_contact - contact).abs() < 2.0 * h_at(contact),
        "contact {m_contact} vs {contact}"
    );
    assert!(
        (m_shock - shock).abs() < 2.0 * h_at(shock),
        "shock {m_shock} vs {shock}"
    );

    // Plateaus, away from the jumps by 1.5 smoothing lengths (the post-shock plateau is only ~5h
    // wide at this resolution).
    let plateau_rho = mean(
        &x,
        rho,
        contact + 1.5 * h_at(contact),
        shock - 1.5 * h_at(shock),
    );
    let plateau_p = mean(
        &x,
        &pres,
        tail + 1.5 * h_at(tail),
        shock - 1.5 * h_at(shock),
    );
    println!(
        "plateau ρ {plateau_rho:.5} (exact {rho_r:.5}), P {plateau_p:.5} (exact {:.5})",
        exact.p_star
    );
    assert!((plateau_rho / rho_r - 1.0).abs() < 0.05);
    assert!((plateau_p / exact.p_star - 1.0).abs() < 0.05);

    // L1 errors over 0 ≤ x < 1.05 (clear of the mirror interface's waves).
    let (mut l1, mut count) = ([0.0f64; 3], 0usize);
    for i in 0..p.len() {
        if x[i] >= 0.0 && x[i] < 1.05 {
            let e = exact.sample((x[i] - 0.5) / t);
            l1[0] += (rho[i] - e.density).abs();
            l1[1] += (v[i] - e.velocity).abs();
            l1[2] += (pres[i] - e.pressure).abs();
            count += 1;
        }
    }
    let l1 = l1.map(|s| s / count as f64);
    println!(
        "L1 ({:?}, {} particles, {} steps): rho {:.5}, v {:.5}, P {:.5}; energy drift {:.2e}",
        params.initial,
        p.len(),
        summary.steps,
        l1[0],
        l1[1],
        l1[2],
        summary.energy_drift()
    );
    // Conservation: momentum to round-off of its scale Σ m |v|; energy to the integrator's accuracy.
    let scale: f64 = (0..p.len()).map(|i| p.mass[i] * v[i].abs()).sum();
    assert!(
        summary
            .last
            .momentum
            .iter()
            .all(|&q| q.abs() <= 1e-12 * scale),
        "{:?} vs scale {scale}",
        summary.last.momentum
    );
    assert!(summary.energy_drift().abs() < 1e-3);
    l1
}

/// L1 errors measured at the shipped resolution (32 fcc cells per unit length on the left,
/// 2304 particles) on 2026-12-13.
const PIN_RHO: f64 = 0.01693;
const PIN_V: f64 = 0.02627;
const PIN_P: f64 = 0.01850;
