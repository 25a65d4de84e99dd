//! Periodic boundaries by ghost particles ([`starsph::boundary`]): every property is checked on
//! *every* particle, faces, edges and corners included, against an exact expectation:
//!
//! 1. [`lattice_density_ratios_match_table_at_every_particle`]: sc, bcc and fcc lattices filling a
//!    periodic cube, uniform h = η n^{-1/3}: ρ̂/ρ equals the `docs/VALIDATION.md` table at every
//!    particle, and all particles agree to rounding.
//! 2. [`lattice_in_a_box_barely_larger_than_the_support`]: the same with the box edge between the
//!    kernel support 2h and 4h, so that a particle meets images on both sides of itself.
//! 3. [`sc_eta_1_2_has_57_neighbours_at_every_particle`].
//! 4. [`exact_h_matches_minimum_image_brute_force`]: exact-N_N h equals the O(N²) minimum-image
//!    k-th-neighbour result bit for bit and every particle has exactly N_N neighbours within 2h, in a
//!    fully periodic box, a slab periodic in x only, and a tube periodic in y and z only; and a set
//!    whose first ghost margin is too small (dense centre, sparse faces) takes a second round.
//! 5. [`density_matches_minimum_image_brute_force`]: the density with varied masses and varied h
//!    equals the O(N²) minimum-image symmetrised sum to 1e-13 relative, for the same three
//!    periodicities.
//! 6. [`translation_invariance`]: shifting every particle by a fixed vector and wrapping changes
//!    neither h nor ρ beyond rounding.
//! 7. [`poisson_mean_over_all_particles`]: Poisson points, fixed h: the mean of ρ̂/ρ over all
//!    particles is 1 + 32/(3 N_N) (less 1/N), within 4 standard errors computed exactly.
//! 8. [`errors_name_what_is_wrong`]: box not larger than 2h, particle outside, bad box, bad lengths.
//!
//! Run with `cargo test -p starsph --test periodic -- --nocapture` for the measured values.

use std::f64::consts::PI;

use starsph::boundary::{make_ghosts, periodic_density, PeriodicBox, PeriodicSummary, Smoothing};
use starsph::kernel::{Kernel, M4};
use starsph::math::{Aabb, Vec3};
use starsph::setup::lattice::{lattice_cells, LatticeKind};
use starsph::setup::random::{uniform_random, Xoshiro256PlusPlus};
use starsph::Error;

/// ∫W² dV · h³ for M4, 491/(1260π) (VALIDATION.md: 0.12404).
const M4_W2: f64 = 491.0 / (1260.0 * PI);

/// VALIDATION.md table: (η, sc, bcc, fcc).
const TABLE: [(f64, [f64; 3]); 4] = [
    (1.0, [0.999972, 0.999736, 0.997491]),
    (1.2, [1.000810, 0.995059, 0.998000]),
    (1.5, [1.001795, 1.003470, 1.003363]),
    (2.0, [1.000079, 0.999573, 0.999954]),
];

const KINDS: [LatticeKind; 3] = [LatticeKind::Sc, LatticeKind::Bcc, LatticeKind::Fcc];

/// Results of [`periodic_density`] for real particles.
struct Run {
    h: Vec<f64>,
    rho: Vec<f64>,
    count: Vec<u32>,
    summary: PeriodicSummary,
}

fn run(bx: &PeriodicBox, smoothing: Smoothing, position: &[Vec3], mass: &[f64], h: &[f64]) -> Run {
    let n = position.len();
    let mut out = Run {
        h: h.to_vec(),
        rho: vec![0.0; n],
        count: vec![0; n],
        summary: PeriodicSummary {
            margin: 0.0,
            ghosts: 0,
            rounds: 0,
        },
    };
    out.summary = periodic_density(
        &M4,
        bx,
        smoothing,
        position,
        mass,
        &mut out.h,
        &mut out.rho,
        &mut out.count,
    )
    .unwrap();
    out
}

/// The image of `xj` along axis k nearest to `xi`, as the ghosts compute it (`xj + shift`,
/// shift ∈ {0, +L, −L}), returned as the separation `xi − image`. Open axes: `xi − xj`.
fn nearest_separation(bx: &PeriodicBox, k: usize, xi: f64, xj: f64) -> f64 {
    let d0 = xi - xj;
    if !bx.periodic[k] {
        return d0;
    }
    let l = bx.length(k);
    [d0, xi - (xj + l), xi - (xj + -l)]
        .into_iter()
        .fold(d0, |best, d| if d.abs() < best.abs() { d } else { best })
}

/// Squared minimum-image distance, with the same floating-point operations as the ghosts and the
/// h solve (separation per axis, then dx² + dy² + dz² left to right), so that results can be
/// compared bit for bit.
fn min_image_d2(bx: &PeriodicBox, a: &Vec3, b: &Vec3) -> f64 {
    let dx = nearest_separation(bx, 0, a[0], b[0]);
    let dy = nearest_separation(bx, 1, a[1], b[1]);
    let dz = nearest_separation(bx, 2, a[2], b[2]);
    dx * dx + dy * dy + dz * dz
}

/// O(N²) exact h: support · h = ½ (d_N + d_{N+1}) with minimum-image distances (d_1 = 0 is self).
fn brute_force_h(bx: &PeriodicBox, p: &[Vec3], neighbours: usize, support: f64) -> Vec<f64> {
    p.iter()
        .map(|pi| {
            let mut d2: Vec<f64> = p.iter().map(|pj| min_image_d2(bx, pi, pj)).collect();
            d2.sort_by(f64::total_cmp);
            0.5 * (d2[neighbours - 1].sqrt() + d2[neighbours].sqrt()) / support
        })
        .collect()
}

/// O(N²) symmetrised density Σ_j m_j ½ [W(r_ij, h_i) + W(r_ij, h_j)] and gather counts, minimum
/// image.
fn brute_force_density(bx: &PeriodicBox, p: &[Vec3], m: &[f64], h: &[f64]) -> (Vec<f64>, Vec<u32>) {
    let kernel = M4;
    (0..p.len())
        .map(|i| {
            let mut rho = 0.0;
            let mut count = 0;
            for j in 0..p.len() {
                let r = min_image_d2(bx, &p[i], &p[j]).sqrt();
                rho += m[j] * 0.5 * (kernel.w(r, h[i]) + kernel.w(r, h[j]));
                count += (r < kernel.support_radius(h[i])) as u32;
            }
            (rho, count)
        })
        .unzip()
}

/// Random points in `bx` with masses varied by a factor 9 (mean 1/N of the box volume).
fn random_set(bx: &PeriodicBox, n: usize, seed: u64) -> (Vec<Vec3>, Vec<f64>) {
    let bounds = Aabb {
        lo: bx.lo,
        hi: bx.hi,
    };
    let p = uniform_random(n, bounds, 1.0, seed).unwrap();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x5eed);
    let m = p
        .mass
        .iter()
        .map(|&m| m * (0.2 + 1.6 * rng.uniform_f64()))
        .collect();
    (p.position, m)
}

/// ρ̂/ρ of every particle of a periodic cube of `cells` unit cells of `kind` at η.
fn lattice_ratios(
    kind: LatticeKind,
    eta: f64,
    cells: usize,
) -> (Vec<f64>, Vec<u32>, PeriodicSummary) {
    let l = cells as f64;
    let bounds = Aabb {
        lo: [0.0; 3],
        hi: [l; 3],
    };
    let p = lattice_cells(kind, [cells; 3], bounds).unwrap();
    let bx = PeriodicBox::from_aabb(&bounds, [true; 3]).unwrap();
    let n_density = kind.basis_size() as f64; // sites per unit volume (unit cell edge)
    let h = eta / n_density.cbrt();
    let r = run(
        &bx,
        Smoothing::Fixed,
        &p.position,
        &p.mass,
        &vec![h; p.len()],
    );
    // ρ = total mass / volume = 1 by construction of the generator's masses.
    let rho_true = p.mass.iter().sum::<f64>() / l.powi(3);
    assert!((rho_true - 1.0).abs() < 1e-12);
    (
        r.rho.iter().map(|&x| x / rho_true).collect(),
        r.count,
        r.summary,
    )
}

/// Checks every ratio against the table value (±2e-6) and their spread (1e-12 relative).
fn check_lattice(cells_for: impl Fn(f64) -> usize, label: &str) {
    // Tolerances as in density_validation.rs: the table has 6 decimals (±5e-7), and ±2e-6 is far
    // below the smallest physical change (losing the outermost sc shell at η = 2: ~1e-3). In a
    // periodic lattice every particle sees the same infinite lattice, so all ratios agree to the
    // rounding of ~10² positive terms (1e-12 relative).
    println!("{label}: ρ̂/ρ (M4, uniform h = η n^(-1/3)) at every particle, vs VALIDATION.md");
    println!("| η | lattice | cells | N | ghosts | min | max | table | max |difference| |");
    let mut failures = Vec::new();
    for (eta, expected) in TABLE {
        for (&kind, &want) in KINDS.iter().zip(&expected) {
            let h = eta / (kind.basis_size() as f64).cbrt();
            let cells = cells_for(2.0 * h);
            let (ratios, _, s) = lattice_ratios(kind, eta, cells);
            let lo = ratios.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = ratios.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let worst = (lo - want).abs().max((hi - want).abs());
            println!("| {eta} | {kind} | {cells} | {} | {} | {lo:.9} | {hi:.9} | {want:.6} | {worst:.2e} |", ratios.len(), s.ghosts);
            assert!(
                hi - lo <= 1e-12 * hi,
                "{kind} η = {eta}: ratios spread over [{lo}, {hi}]"
            );
            if worst > 2e-6 {
                failures.push(format!(
                    "{kind} η = {eta}: measured [{lo:.9}, {hi:.9}], table {want:.6}"
                ));
            }
        }
    }
    assert!(
        failures.is_empty(),
        "{label}: lattice ratios disagree with VALIDATION.md:\n{}",
        failures.join("\n")
    );
}

#[test]
fn lattice_density_ratios_match_table_at_every_particle() {
    // Edge > 2 · 2h: the minimum-image regime (each particle meets one image of each other).
    check_lattice(
        |support_radius| (2.0 * support_radius).floor() as usize + 1,
        "box > 4h",
    );
}

#[test]
fn lattice_in_a_box_barely_larger_than_the_support() {
    // 2h < edge ≤ 4h: a particle's support holds two images of some particles (and of itself,
    // across the box), on both sides. The ghosts give the full sum over images, i.e. the infinite
    // lattice, so the table value must still hold at every particle.
    check_lattice(
        |support_radius| support_radius.floor() as usize + 1,
        "2h < box ≤ 4h",
    );
}

#[test]
fn sc_eta_1_2_has_57_neighbours_at_every_particle() {
    // 2h = 2.4 (unit spacing): shells |r|² = 0, 1, 2, 3, 4, 5 hold 1 + 6 + 12 + 8 + 6 + 24 = 57
    // sites, the next (|r|² = 6) is at 2.449 > 2.4. Every particle, faces and corners included.
    for cells in [3, 5, 8] {
        let (_, counts, s) = lattice_ratios(LatticeKind::Sc, 1.2, cells);
        println!(
            "sc η = 1.2, {cells}³ cells, {} ghosts: counts min {} max {} (expected 57)",
            s.ghosts,
            counts.iter().min().unwrap(),
            counts.iter().max().unwrap()
        );
        assert!(counts.iter().all(|&c| c == 57), "{cells}³: {counts:?}");
    }
}

/// The three periodicities tested: full, a slab periodic in x, a tube periodic in y and z (Sod).
const PERIODICITIES: [[bool; 3]; 3] = [
    [true, true, true],
    [true, false, false],
    [false, true, true],
];

#[test]
fn exact_h_matches_minimum_image_brute_force() {
    // The brute force takes the k-th smallest minimum-image distance with the same arithmetic as
    // the ghosts and the h solve, so h must agree bit for bit. With h from ½ (d_N + d_{N+1}) and
    // no ties (random points), exactly N_N particles lie within 2h (self included).
    let nn = 48;
    let bx0 = PeriodicBox::new([-0.3, 1.0, 0.2], [0.9, 2.1, 1.2], [true; 3]).unwrap();
    for periodic in PERIODICITIES {
        let bx = PeriodicBox { periodic, ..bx0 };
        let (p, m) = random_set(&bx, 2000, 31);
        let r = run(&bx, Smoothing::Neighbours(nn), &p, &m, &vec![0.0; p.len()]);
        let h_bf = brute_force_h(&bx, &p, nn, 2.0);
        let differ = (0..p.len())
            .filter(|&i| r.h[i].to_bits() != h_bf[i].to_bits())
            .count();
        let (_, counts) = brute_force_density(&bx, &p, &m, &r.h);
        let bad_counts = counts.iter().filter(|&&c| c != nn as u32).count();
        println!(
            "periodic {periodic:?}: N = {}, margin {:.4}, {} ghosts, {} round(s): h differing from brute force {differ}, \
             min-image counts ≠ {nn}: {bad_counts}, production counts ≠ {nn}: {}",
            p.len(),
            r.summary.margin,
            r.summary.ghosts,
            r.summary.rounds,
            r.count.iter().filter(|&&c| c != nn as u32).count()
        );
        assert_eq!(differ, 0, "{periodic:?}");
        assert_eq!(bad_counts, 0, "{periodic:?}");
        assert!(r.count.iter().all(|&c| c == nn as u32), "{periodic:?}");
        // The minimum-image regime holds: support · h_max < half the shortest periodic edge.
        let h_max = r.h.iter().copied().fold(0.0, f64::max);
        assert!(2.0 * h_max < 0.5 * bx.shortest_periodic_length());
    }

    // Dense centre, sparse near the faces: the first margin (from the mean density) is too small
    // for the face particles, so a second round is needed, and h must still be exact.
    let bx = PeriodicBox::new([0.0; 3], [1.0; 3], [true; 3]).unwrap();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(77);
    let p: Vec<Vec3> = (0..2000)
        .map(|i| {
            let (lo, width) = if i < 1600 { (0.35, 0.3) } else { (0.0, 1.0) };
            std::array::from_fn(|_| lo + width * rng.uniform_f64())
        })
        .collect();
    let m = vec![1.0 / 2000.0; p.len()];
    let nn = 32;
    let r = run(&bx, Smoothing::Neighbours(nn), &p, &m, &vec![0.0; p.len()]);
    let h_bf = brute_force_h(&bx, &p, nn, 2.0);
    let differ = (0..p.len())
        .filter(|&i| r.h[i].to_bits() != h_bf[i].to_bits())
        .count();
    println!(
        "clustered centre: margin {:.4}, {} ghosts, {} rounds, h differing from brute force {differ}",
        r.summary.margin, r.summary.ghosts, r.summary.rounds
    );
    assert_eq!(r.summary.rounds, 2);
    assert_eq!(differ, 0);
    assert!(2.0 * r.h.iter().copied().fold(0.0, f64::max) < 0.5);
}

#[test]
fn density_matches_minimum_image_brute_force() {
    // All terms are ≥ 0 and at most a few hundred are non-zero, so a different summation order
    // changes the sum by ≲ 10² ε relative: 1e-13 is the bound. Masses vary by 9×, and h is the
    // exact-N_N h perturbed by up to ±30 % (fixed-h run), so neighbourhoods are far from
    // reflexive and both halves of every pair, with the ghosts' h, are exercised.
    let bx0 = PeriodicBox::new([0.0, -1.0, 0.5], [1.0, 0.2, 1.4], [true; 3]).unwrap();
    for periodic in PERIODICITIES {
        let bx = PeriodicBox { periodic, ..bx0 };
        let (p, m) = random_set(&bx, 2000, 41);
        let exact = run(&bx, Smoothing::Neighbours(40), &p, &m, &vec![0.0; p.len()]);
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(42);
        let h: Vec<f64> = exact
            .h
            .iter()
            .map(|&h| h * (0.7 + 0.6 * rng.uniform_f64()))
            .collect();
        for (label, r, hh) in [
            ("exact h", exact.rho.clone(), exact.h.clone()),
            (
                "varied h",
                run(&bx, Smoothing::Fixed, &p, &m, &h).rho,
                h.clone(),
            ),
        ] {
            let (rho_bf, _) = brute_force_density(&bx, &p, &m, &hh);
            let worst = (0..p.len())
                .map(|i| (r[i] - rho_bf[i]).abs() / rho_bf[i])
                .fold(0.0, f64::max);
            println!("periodic {periodic:?}, {label}: max |ρ − ρ_brute| / ρ_brute = {worst:.2e} (bound 1e-13)");
            assert!(worst <= 1e-13, "{periodic:?} {label}: {worst:e}");
        }
        let fixed = run(&bx, Smoothing::Fixed, &p, &m, &h);
        let (_, counts_bf) = brute_force_density(&bx, &p, &m, &h);
        assert_eq!(fixed.count, counts_bf, "{periodic:?}");
        assert!(fixed.h == h);
    }
}

#[test]
fn translation_invariance() {
    // A periodic box has no preferred origin: moving every particle by a fixed vector and wrapping
    // it back gives the same configuration, so h and ρ change only by the rounding of the shifted
    // coordinates (~ε L per coordinate → ≲ 1e-13 relative after the sums).
    let bx = PeriodicBox::new([-0.5, 0.0, 0.0], [0.7, 1.0, 0.9], [true; 3]).unwrap();
    let (p, m) = random_set(&bx, 3000, 51);
    let base = run(&bx, Smoothing::Neighbours(48), &p, &m, &vec![0.0; p.len()]);
    for shift in [[0.3137, -0.71, 0.05], [1.9, 2.5, -3.3], [0.0, 0.0, 0.45]] {
        let moved: Vec<Vec3> = p
            .iter()
            .map(|q| {
                let mut x = [q[0] + shift[0], q[1] + shift[1], q[2] + shift[2]];
                bx.wrap(&mut x);
                x
            })
            .collect();
        let r = run(
            &bx,
            Smoothing::Neighbours(48),
            &moved,
            &m,
            &vec![0.0; p.len()],
        );
        let rel = |a: &[f64], b: &[f64]| {
            (0..a.len())
                .map(|i| (a[i] - b[i]).abs() / b[i])
                .fold(0.0, f64::max)
        };
        let (dh, drho) = (rel(&r.h, &base.h), rel(&r.rho, &base.rho));
        println!(
            "shift {shift:?}: max relative change of h {dh:.2e}, of ρ {drho:.2e} (bound 1e-13)"
        );
        assert!(
            dh <= 1e-13 && drho <= 1e-13,
            "shift {shift:?}: h {dh:e}, ρ {drho:e}"
        );
        assert_eq!(r.count, base.count);
    }
}

#[test]
fn poisson_mean_over_all_particles() {
    // N Poisson points in a periodic unit box, ρ = 1 (m = 1/N), fixed h with N_N = (32π/3) n h³.
    //
    // Expected mean: the self term m W(0, h) = 1/(π n h³) = 32/(3 N_N); each of the N − 1 others
    // contributes on average m ∫W dV / V over the images = m/V, i.e. (N − 1)/N in total. So
    // E[mean ρ̂/ρ] = 1 − 1/N + 32/(3 N_N).
    //
    // Standard error, exactly: mean ρ̂/ρ = self term + (2/N) Σ_{pairs} m W_ij / ρ. On a torus the
    // conditional mean E[W_ij | x_i] is the same for every x_i, so distinct pair terms are
    // uncorrelated (a degenerate U-statistic) and Var = (4/N²) · N(N−1)/2 · Var(m W_ij)/ρ², with
    // E[W_ij²] = 0.12404/(h³ V): σ² ≈ 2 · 0.12404 / (N n h³). Unlike an open box, no correlation
    // correction or block estimate is needed. Allowed: 4σ.
    let n_points = 40_000;
    let nn = 48.0;
    let bounds = Aabb {
        lo: [0.0; 3],
        hi: [1.0; 3],
    };
    let bx = PeriodicBox::from_aabb(&bounds, [true; 3]).unwrap();
    let p = uniform_random(n_points, bounds, 1.0, 61).unwrap();
    let n = n_points as f64;
    let h = (3.0 * nn / (32.0 * PI * n)).cbrt();
    let r = run(
        &bx,
        Smoothing::Fixed,
        &p.position,
        &p.mass,
        &vec![h; p.len()],
    );
    let mean = r.rho.iter().sum::<f64>() / n;
    let expected = 1.0 - 1.0 / n + 32.0 / (3.0 * nn);
    let sigma = (2.0 * M4_W2 / (n * n * h.powi(3))).sqrt();
    // Gather count: 1 + (N − 1) (4π/3)(2h)³ = 1 + N_N (N − 1)/N on average; the same U-statistic
    // argument gives σ² ≈ 2 p (N − 1)/N, p = (4π/3)(2h)³ the probability of one pair.
    let mean_count = r.count.iter().map(|&c| c as f64).sum::<f64>() / n;
    let pair = 4.0 * PI / 3.0 * (2.0 * h).powi(3);
    let expected_count = 1.0 + pair * (n - 1.0);
    let sigma_count = (2.0 * pair * (n - 1.0) / n).sqrt();
    println!(
        "Poisson, periodic, N = {n_points}, N_N = {nn}, {} ghosts: mean ρ̂/ρ = {mean:.5}, expected {expected:.5} ± {:.5} (4σ); \
         mean N_i = {mean_count:.3}, expected {expected_count:.3} ± {:.3} (4σ)",
        r.summary.ghosts,
        4.0 * sigma,
        4.0 * sigma_count
    );
    // The self term (0.222) must be resolved, not lost in noise.
    assert!(4.0 * sigma < 0.05 * (32.0 / (3.0 * nn)));
    assert!(
        (mean - expected).abs() <= 4.0 * sigma,
        "mean {mean} vs {expected} ± {}",
        4.0 * sigma
    );
    assert!(
        (mean_count - expected_count).abs() <= 4.0 * sigma_count,
        "count {mean_count} vs {expected_count}"
    );
}

#[test]
fn errors_name_what_is_wrong() {
    let bx = PeriodicBox::new([0.0; 3], [1.0, 1.0, 0.3], [true; 3]).unwrap();
    let (p, m) = random_set(&bx, 200, 71);
    let n = p.len();
    let (mut rho, mut count) = (vec![0.0; n], vec![0u32; n]);

    // Box not larger than 2h along z (0.3 ≤ 2 · 0.15).
    let mut h = vec![0.15; n];
    match periodic_density(
        &M4,
        &bx,
        Smoothing::Fixed,
        &p,
        &m,
        &mut h,
        &mut rho,
        &mut count,
    ) {
        Err(Error::InvalidParameter { name, message }) => {
            assert_eq!(name, "box");
            assert!(
                message.contains("along z") && message.contains("not larger than"),
                "{message}"
            );
        }
        other => panic!("{other:?}"),
    }
    // The same h is fine when z is open.
    let open_z = PeriodicBox {
        periodic: [true, true, false],
        ..bx
    };
    assert!(periodic_density(
        &M4,
        &open_z,
        Smoothing::Fixed,
        &p,
        &m,
        &mut h,
        &mut rho,
        &mut count
    )
    .is_ok());
    // And make_ghosts alone says the same.
    assert!(
        matches!(make_ghosts(&p, &bx, 0.3), Err(Error::InvalidParameter { ref name, .. }) if name == "box")
    );

    // A particle outside the box (on hi, which belongs to the next period).
    let mut outside = p.clone();
    outside[17][1] = 1.0;
    let mut h = vec![0.05; n];
    match periodic_density(
        &M4,
        &bx,
        Smoothing::Fixed,
        &outside,
        &m,
        &mut h,
        &mut rho,
        &mut count,
    ) {
        Err(Error::InvalidParticle {
            index: 17,
            field: "y",
            value,
            ..
        }) => assert_eq!(value, 1.0),
        other => panic!("{other:?}"),
    }
    // Outside along an open axis is allowed.
    let mut off_axis = p.clone();
    off_axis[17][2] = 5.0;
    assert!(periodic_density(
        &M4,
        &PeriodicBox {
            periodic: [true, true, false],
            ..bx
        },
        Smoothing::Fixed,
        &off_axis,
        &m,
        &mut h,
        &mut rho,
        &mut count
    )
    .is_ok());

    // Bad boxes.
    for (lo, hi) in [
        ([0.0; 3], [1.0, 1.0, 0.0]),
        ([0.0; 3], [-1.0, 1.0, 1.0]),
        ([0.0, f64::NAN, 0.0], [1.0; 3]),
    ] {
        assert!(
            matches!(PeriodicBox::new(lo, hi, [true; 3]), Err(Error::InvalidParameter { ref name, .. }) if name == "box"),
            "{lo:?} {hi:?}"
        );
    }

    // Bad h, bad mass, bad lengths, bad N_N.
    let mut bad_h = vec![0.05; n];
    bad_h[3] = 0.0;
    assert!(matches!(
        periodic_density(
            &M4,
            &bx,
            Smoothing::Fixed,
            &p,
            &m,
            &mut bad_h,
            &mut rho,
            &mut count
        ),
        Err(Error::InvalidParticle {
            index: 3,
            field: "h",
            ..
        })
    ));
    let mut bad_m = m.clone();
    bad_m[4] = -1.0;
    assert!(matches!(
        periodic_density(
            &M4,
            &bx,
            Smoothing::Fixed,
            &p,
            &bad_m,
            &mut h,
            &mut rho,
            &mut count
        ),
        Err(Error::InvalidParticle {
            index: 4,
            field: "m",
            ..
        })
    ));
    assert!(matches!(
        periodic_density(
            &M4,
            &bx,
            Smoothing::Fixed,
            &p,
            &m[1..],
            &mut h,
            &mut rho,
            &mut count
        ),
        Err(Error::LengthMismatch { what: "masses", .. })
    ));
    assert!(matches!(
        periodic_density(
            &M4,
            &bx,
            Smoothing::Neighbours(n),
            &p,
            &m,
            &mut h,
            &mut rho,
            &mut count
        ),
        Err(Error::TooFewParticles { .. })
    ));
}
