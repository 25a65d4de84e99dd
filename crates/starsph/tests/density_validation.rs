//! Validation of the kernel density sum against `docs/VALIDATION.md`, section "Kernel and density
//! summation (M4 cubic spline, support 2h)". Each test checks one stated property:
//!
//! 1. [`lattice_density_ratios_match_table`]: the summed density over the true density on sc, bcc and
//!    fcc lattices with uniform h = η n^{-1/3}, η = 1.0, 1.2, 1.5, 2.0, equals the table (6 decimals).
//! 2. [`sc_lattice_eta_1_2_has_57_neighbours`]: on sc at η = 1.2, 57 particles (self included) lie
//!    within 2h.
//! 3. [`poisson_mean_and_scatter`]: Poisson points with fixed h give mean ρ̂/ρ = 1 + 32/(3 N_N) and
//!    relative standard deviation 2.039/√N_N, N_N = (32π/3) n h³.
//! 4. [`uniform_h_symmetrised_equals_plain_gather`]: with uniform h the symmetrised (gather-scatter)
//!    density equals the plain gather sum Σ_j m_j W(r_ij, h).
//! 5. [`production_matches_references_on_clustered_set`]: the production [`density::density`] equals
//!    [`density::density_scatter_reference`] and [`density::density_brute_force`] on a strongly
//!    clustered set (h spanning ~10³) with exact-N_N smoothing lengths, and every gather count is N_N.
//! 6. [`smoothing_bias_quadratic_profile`]: for ρ = 1 + a x² the estimate is ρ + 0.3 a h².
//! 7. [`tabulated_m4_density_within_interpolation_bound`]: the tabulated M4 density differs from the
//!    analytic M4 density by no more than the table's interpolation bound implies (value printed).
//!
//! The lattices are finite (no periodic boundary yet): each is built large enough that some
//! particles lie farther than 2h (plus a margin) from every face, and only those, whose whole
//! kernel support is filled with lattice sites, are checked.
//!
//! Run with `cargo test -p starsph --test density_validation -- --nocapture` to see the measured
//! values next to the expected ones.

use std::f64::consts::PI;

use starsph::density::{density, density_brute_force, density_scatter_reference};
use starsph::kernel::{Kernel, Tabulated, WendlandC4, M4};
use starsph::math::{distance2, Aabb, Vec3};
use starsph::setup::lattice::{lattice_cells, LatticeKind};
use starsph::setup::random::{uniform_random, Xoshiro256PlusPlus};
use starsph::smoothing::exact_smoothing_lengths;
use starsph::tree::Tree;
use starsph::Particles;

/// Margin, in lattice cell edges, added to 2h when selecting interior particles, so that rounding
/// of the site coordinates cannot put a site needed by the kernel sum outside the box.
const MARGIN: f64 = 0.25;

/// The M4 constant ∫W² dV · h³ = 491/(1260π) = 0.1240398… (VALIDATION.md: 0.12404).
const M4_W2: f64 = 491.0 / (1260.0 * PI);

/// Number density of `kind` with unit cell edge: basis sites per unit volume.
fn number_density(kind: LatticeKind) -> f64 {
    kind.basis_size() as f64
}

/// A cube [0, m]³ of m³ unit cells of `kind` (cell edge 1), masses V/N so that ρ = 1.
fn unit_lattice(kind: LatticeKind, m: usize) -> Particles {
    let l = m as f64;
    lattice_cells(
        kind,
        [m; 3],
        Aabb {
            lo: [0.0; 3],
            hi: [l; 3],
        },
    )
    .unwrap()
}

/// The smallest cube of unit cells that has particles farther than `2h + MARGIN` from every face
/// (at least two cells beyond twice that distance).
fn cells_for(h: f64) -> usize {
    (2.0 * (2.0 * h + MARGIN)).ceil() as usize + 2
}

/// Indices of the particles farther than `distance` from every face of `bounds`.
fn interior(position: &[Vec3], bounds: &Aabb, distance: f64) -> Vec<usize> {
    (0..position.len())
        .filter(|&i| {
            (0..3).all(|k| {
                position[i][k] - bounds.lo[k] > distance && bounds.hi[k] - position[i][k] > distance
            })
        })
        .collect()
}

/// Production density with the given (uniform or not) smoothing lengths.
fn production<K: Kernel>(kernel: &K, p: &Particles, h: &[f64]) -> (Vec<f64>, Vec<u32>) {
    let n = p.len();
    let mut tree = Tree::build(&p.position).unwrap();
    let (mut rho, mut count) = (vec![0.0; n], vec![0u32; n]);
    density(kernel, &mut tree, &p.mass, h, &mut rho, &mut count).unwrap();
    (rho, count)
}

/// ρ̂/ρ on interior lattice particles of `kind` at η, with the interior indices.
fn lattice_ratio(kind: LatticeKind, eta: f64) -> (Vec<f64>, Vec<u32>) {
    let n = number_density(kind);
    let h = eta / n.cbrt();
    let m = cells_for(h);
    let p = unit_lattice(kind, m);
    let (rho, count) = production(&M4, &p, &vec![h; p.len()]);
    let bounds = Aabb {
        lo: [0.0; 3],
        hi: [m as f64; 3],
    };
    let inner = interior(&p.position, &bounds, 2.0 * h + MARGIN);
    assert!(!inner.is_empty());
    // True density: total mass / volume = 1 by construction of the generator's masses.
    let total: f64 = p.mass.iter().sum();
    let rho_true = total / (m as f64).powi(3);
    assert!((rho_true - 1.0).abs() < 1e-12);
    (
        inner.iter().map(|&i| rho[i] / rho_true).collect(),
        inner.iter().map(|&i| count[i]).collect(),
    )
}

/// VALIDATION.md table: (η, sc, bcc, fcc).
const TABLE: [(f64, [f64; 3]); 4] = [
    (1.0, [0.999972, 0.999736, 0.997491]),
    (1.2, [1.000810, 0.995059, 0.998000]),
    (1.5, [1.001795, 1.003470, 1.003363]),
    (2.0, [1.000079, 0.999573, 0.999954]),
];

const KINDS: [LatticeKind; 3] = [LatticeKind::Sc, LatticeKind::Bcc, LatticeKind::Fcc];

#[test]
fn lattice_density_ratios_match_table() {
    // The table has 6 decimals, so a correct entry is within 5e-7 of the true ratio; ±2e-6 leaves
    // room for that rounding and nothing a wrong η, density or missing shell could hide in (the
    // smallest such change, losing the outermost sc shell at η = 2.0 (|r|² = 14, 48 sites), moves the
    // ratio by ≈ 1e-3).
    // Every interior particle sees the same infinite lattice inside its support, so all interior
    // ratios must agree to rounding (1e-12 relative: ~10² positive terms of size ~1e-2).
    println!("lattice ρ̂/ρ (M4, uniform h = η n^(-1/3)): measured vs VALIDATION.md");
    println!("| η | lattice | interior | measured | table | difference |");
    let mut failures = Vec::new();
    for (eta, expected) in TABLE {
        for (kind, &want) in KINDS.iter().zip(&expected) {
            let (ratios, _) = lattice_ratio(*kind, eta);
            let lo = ratios.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = ratios.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            assert!(
                hi - lo <= 1e-12 * hi,
                "{kind} η = {eta}: interior ratios spread over [{lo}, {hi}]"
            );
            println!(
                "| {eta} | {kind} | {} | {:.9} | {want:.6} | {:+.2e} |",
                ratios.len(),
                lo,
                lo - want
            );
            if (lo - want).abs() > 2e-6 {
                failures.push(format!(
                    "{kind} η = {eta}: measured {lo:.9}, table {want:.6}"
                ));
            }
        }
    }
    assert!(
        failures.is_empty(),
        "lattice ratios disagree with VALIDATION.md:\n{}",
        failures.join("\n")
    );
}

#[test]
fn sc_lattice_eta_1_2_has_57_neighbours() {
    // At η = 1.2 on sc (unit spacing) 2h = 2.4, and the sites with |r|² < 5.76, i.e. |r|² ≤ 5, are
    // 1 + 6 + 12 + 8 + 6 + 24 = 57 (shells |r|² = 0, 1, 2, 3, 4, 5); the next shell (|r|² = 6) is
    // at 2.449 > 2.4, so the count is exact and must be exactly 57 everywhere in the interior.
    let (_, counts) = lattice_ratio(LatticeKind::Sc, 1.2);
    println!(
        "sc η = 1.2: gather counts of {} interior particles: min {}, max {} (expected 57)",
        counts.len(),
        counts.iter().min().unwrap(),
        counts.iter().max().unwrap()
    );
    assert!(counts.iter().all(|&c| c == 57), "{counts:?}");
}

/// Mean, standard deviation of `x`.
fn mean_std(x: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    let mean = x.iter().sum::<f64>() / n;
    let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, var.sqrt())
}

#[test]
fn poisson_mean_and_scatter() {
    // Random (Poisson) points at number density n, fixed h with (32π/3) n h³ = N_N.
    //
    // Expected values (VALIDATION.md), including the self term: the expected sum over the others
    // is ρ ∫W dV = ρ (Campbell's theorem), and the self term is m W(0, h) = m/(π h³), i.e.
    // W(0)/n = 1/(π n h³) = 32/(3 N_N) in units of ρ = m n; so mean ρ̂/ρ = 1 + 32/(3 N_N). The
    // variance of the sum over the others is m² n ∫W² dV = ρ² · 0.12404/(n h³), so the standard
    // deviation of ρ̂/ρ (relative to ρ, not to the mean) is s = √(0.12404 · 32π/3 / N_N) =
    // 2.039/√N_N. The gather count likewise has mean 1 + N_N: N_N is the expected number of
    // *other* particles within 2h.
    //
    // Tolerances. Only particles farther than 2h from every face are used (M of them). Their
    // estimates are correlated (neighbours share terms, and the mean density of a region follows
    // the number of points in it), so the naive standard errors s/√M and s/√(2M) are too small:
    // over 16 seeds of 60 000 points the seed-to-seed scatter of the sample standard deviation was
    // 1.4× even a correlation-corrected estimate. So the standard errors are measured here: the
    // interior cube is cut into 3 × 3 × 3 = 27 blocks, each ~5 times wider than the 4h over which
    // estimates are correlated, so the blocks are nearly independent; the standard error of each
    // quantity is the scatter of its 27 block values over √27. Each check allows 5 such standard
    // errors (the block estimate of an SE is itself uncertain by ~1/√(2·26) ≈ 14%, so this is still
    // ≥ 4 true standard errors).
    println!(
        "Poisson points, M4, fixed h: measured vs VALIDATION.md (5σ: 5 block standard errors)"
    );
    println!("| N_N | N | M interior | mean ρ̂/ρ | expected | 5σ | std of ρ̂/ρ | expected | 5σ | mean N_i | expected | 5σ |");
    const B: usize = 3;
    for (nn, n_points, seed) in [(48.0, 400_000usize, 11u64), (100.0, 400_000, 12)] {
        let bounds = Aabb {
            lo: [0.0; 3],
            hi: [1.0; 3],
        };
        // Total mass = volume = 1, so ρ = 1 and m = 1/n.
        let p = uniform_random(n_points, bounds, 1.0, seed).unwrap();
        let n = n_points as f64;
        let h = (3.0 * nn / (32.0 * PI * n)).cbrt();
        let (rho, count) = production(&M4, &p, &vec![h; p.len()]);
        let d = 2.0 * h;
        let inner = interior(&p.position, &bounds, d);
        let m = inner.len();
        let rho_true = 1.0;
        let ratio: Vec<f64> = inner.iter().map(|&i| rho[i] / rho_true).collect();
        let counts: Vec<f64> = inner.iter().map(|&i| count[i] as f64).collect();
        let (mean, std) = mean_std(&ratio);
        let (mean_count, _) = mean_std(&counts);

        // Block values.
        let block_of = |i: usize| -> usize {
            let c = |k: usize| {
                (((p.position[i][k] - d) / (1.0 - 2.0 * d) * B as f64) as usize).min(B - 1)
            };
            c(0) + B * (c(1) + B * c(2))
        };
        let mut blocks = vec![(Vec::new(), Vec::new()); B * B * B];
        for (t, &i) in inner.iter().enumerate() {
            let b = &mut blocks[block_of(i)];
            b.0.push(ratio[t]);
            b.1.push(counts[t]);
        }
        let block_stats: Vec<(f64, f64, f64)> = blocks
            .iter()
            .map(|(r, c)| {
                let (bm, bs) = mean_std(r);
                (bm, bs, mean_std(c).0)
            })
            .collect();
        let k = block_stats.len() as f64;
        let se = |f: &dyn Fn(&(f64, f64, f64)) -> f64| {
            mean_std(&block_stats.iter().map(f).collect::<Vec<_>>()).1 / k.sqrt()
        };
        let (se_mean, se_std, se_count) = (se(&|b| b.0), se(&|b| b.1), se(&|b| b.2));

        let expected_mean = 1.0 + 32.0 / (3.0 * nn);
        let s = 2.039 / nn.sqrt();
        // 2.039 is 4 digits of √(491/(1260π) · 32π/3) = √(491 · 32/3780).
        let s_exact = (M4_W2 * 32.0 * PI / 3.0 / nn).sqrt();
        assert!((s - s_exact).abs() < 5e-4 * s);
        println!(
            "| {nn} | {n_points} | {m} | {mean:.5} | {expected_mean:.5} | {:.5} | {std:.5} | {s:.5} | {:.5} | {mean_count:.3} | {:.1} | {:.3} |",
            5.0 * se_mean,
            5.0 * se_std,
            nn + 1.0,
            5.0 * se_count
        );
        // The self term alone is 32/(3 N_N) = 0.22 (0.11): it must be resolved, not lost in noise.
        assert!(5.0 * se_mean < 0.1 * (expected_mean - 1.0));
        assert!(
            (mean - expected_mean).abs() <= 5.0 * se_mean,
            "N_N = {nn}: mean {mean} vs {expected_mean} ± {}",
            5.0 * se_mean
        );
        assert!(
            (std - s).abs() <= 5.0 * se_std,
            "N_N = {nn}: std {std} vs {s} ± {}",
            5.0 * se_std
        );
        assert!(
            (mean_count - (nn + 1.0)).abs() <= 5.0 * se_count,
            "N_N = {nn}: mean count {mean_count} vs {} ± {}",
            nn + 1.0,
            5.0 * se_count
        );
    }
}

/// Plain gather sum Σ_j m_j W(r_ij, h), brute force.
fn plain_gather<K: Kernel>(kernel: &K, p: &Particles, h: f64) -> Vec<f64> {
    (0..p.len())
        .map(|i| {
            (0..p.len())
                .map(|j| p.mass[j] * kernel.w(distance2(&p.position[i], &p.position[j]).sqrt(), h))
                .sum()
        })
        .collect()
}

#[test]
fn uniform_h_symmetrised_equals_plain_gather() {
    // With h_i = h_j = h, ½ [W(r, h_i) + W(r, h_j)] = W(r, h), so the gather-scatter sum is the plain
    // gather sum term by term; only the summation order differs. All terms are ≥ 0, so the rounding
    // difference is at most ~(number of terms) · ε relative, ~ 10⁻¹³ at worst for ~500 non-zero
    // terms, and typically √terms · ε ~ 10⁻¹⁵: 1e-13 relative is the bound.
    let bounds = Aabb {
        lo: [-1.0; 3],
        hi: [2.0, 1.0, 1.5],
    };
    let mut p = uniform_random(2500, bounds, 1.0, 21).unwrap();
    // Unequal masses, so that each m_j must go with its own W_ij.
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(22);
    for m in p.mass.iter_mut() {
        *m *= 0.2 + 1.6 * rng.uniform_f64();
    }
    let h = 0.18;
    fn check<K: Kernel>(kernel: &K, p: &Particles, h: f64) {
        let sym = production(kernel, p, &vec![h; p.len()]).0;
        let plain = plain_gather(kernel, p, h);
        let worst = (0..p.len())
            .map(|i| (sym[i] - plain[i]).abs() / plain[i])
            .fold(0.0, f64::max);
        println!(
            "uniform h, {}: max |symmetrised − gather| / gather = {worst:.2e} (bound 1e-13)",
            kernel.name()
        );
        assert!(worst <= 1e-13, "{}: {worst:e}", kernel.name());
    }
    check(&M4, &p, h);
    check(&WendlandC4, &p, h);
}

/// A Gaussian deviate (Box–Muller).
fn gaussian(rng: &mut Xoshiro256PlusPlus) -> f64 {
    let u1 = 1.0 - rng.uniform_f64(); // (0, 1]
    let u2 = rng.uniform_f64();
    (-2.0 * u1.ln()).sqrt() * (2.0 * PI * u2).cos()
}

/// ~5000 particles: a sparse uniform background in the unit cube, a Gaussian clump 10³ times
/// smaller (σ = 10⁻³ in a box of size 1), and a thin sheet (0.1 × 0.1 × 10⁻⁵); masses in [0.5, 1.5].
fn clustered_set(seed: u64) -> Particles {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let mut position = Vec::new();
    for _ in 0..2000 {
        position.push([rng.uniform_f64(), rng.uniform_f64(), rng.uniform_f64()]);
    }
    for _ in 0..2000 {
        position.push([
            0.3 + 1e-3 * gaussian(&mut rng),
            0.6 + 1e-3 * gaussian(&mut rng),
            0.4 + 1e-3 * gaussian(&mut rng),
        ]);
    }
    for _ in 0..1000 {
        position.push([
            0.6 + 0.1 * rng.uniform_f64(),
            0.25 + 1e-5 * rng.uniform_f64(),
            0.5 + 0.1 * rng.uniform_f64(),
        ]);
    }
    let mass = (0..position.len())
        .map(|_| 0.5 + rng.uniform_f64())
        .collect();
    Particles::from_positions_masses(position, mass).unwrap()
}

#[test]
fn production_matches_references_on_clustered_set() {
    // All three compute the same sum of the same positive terms W(r_ij, h_i) m_j/2 (the kernel value
    // from the same r_ij² and 1/h), in different orders; as in the uniform-h test the rounding
    // difference is bounded by ~terms · ε, and 1e-13 relative is the bound. With exact-N_N h,
    // 2h_i lies strictly between d_N and d_{N+1} (the N-th and (N+1)-th nearest distances, self
    // first), so the gather count is exactly N_N for every particle: random positions have no
    // distance ties.
    let p = clustered_set(31);
    let nn = 48;
    let tree = Tree::build(&p.position).unwrap();
    let h = exact_smoothing_lengths(&tree, nn, 2.0).unwrap();
    let h_min = h.iter().copied().fold(f64::INFINITY, f64::min);
    let h_max = h.iter().copied().fold(0.0, f64::max);
    println!(
        "clustered set: {} particles, h from {h_min:.3e} to {h_max:.3e} (ratio {:.0})",
        p.len(),
        h_max / h_min
    );
    assert!(
        h_max / h_min > 300.0,
        "the set should span a wide range of h"
    );
    fn check<K: Kernel>(kernel: &K, p: &Particles, h: &[f64], nn: u32) {
        let n = p.len();
        let (fast, fast_count) = production(kernel, p, h);
        let (mut scatter, mut scatter_count) = (vec![0.0; n], vec![0u32; n]);
        density_scatter_reference(
            kernel,
            &p.position,
            &p.mass,
            h,
            &mut scatter,
            &mut scatter_count,
        )
        .unwrap();
        let (mut brute, mut brute_count) = (vec![0.0; n], vec![0u32; n]);
        density_brute_force(
            kernel,
            &p.position,
            &p.mass,
            h,
            &mut brute,
            &mut brute_count,
        )
        .unwrap();
        let rel = |a: &[f64], b: &[f64]| {
            (0..n)
                .map(|i| (a[i] - b[i]).abs() / b[i])
                .fold(0.0, f64::max)
        };
        let (vs_scatter, vs_brute) = (rel(&fast, &scatter), rel(&fast, &brute));
        let (rho_min, rho_max) = (
            fast.iter().copied().fold(f64::INFINITY, f64::min),
            fast.iter().copied().fold(0.0, f64::max),
        );
        println!(
            "clustered, {}: ρ from {rho_min:.2e} to {rho_max:.2e}; max rel. diff vs scatter {vs_scatter:.2e}, vs brute force {vs_brute:.2e} (bound 1e-13)",
            kernel.name()
        );
        assert!(
            vs_scatter <= 1e-13,
            "{}: vs scatter {vs_scatter:e}",
            kernel.name()
        );
        assert!(
            vs_brute <= 1e-13,
            "{}: vs brute force {vs_brute:e}",
            kernel.name()
        );
        assert!(
            fast_count.iter().all(|&c| c == nn),
            "{}: counts not all N_N",
            kernel.name()
        );
        assert_eq!(fast_count, scatter_count);
        assert_eq!(fast_count, brute_count);
    }
    check(&M4, &p, &h, nn as u32);
    check(&Tabulated::default_for(M4), &p, &h, nn as u32);
    check(&WendlandC4, &p, &h, nn as u32);
}

#[test]
fn smoothing_bias_quadratic_profile() {
    // ρ(x) = 1 + a x² realised on an sc lattice (spacing 1, n = 1) by masses m_j = (1 + a x_j²)/n,
    // with uniform h = η. At an interior site i, with x_j = x_i + ξ_j,
    //   ρ̂_i = (1 + a x_i²) Σ_j W_ij/n + 2 a x_i Σ_j ξ_j W_ij/n + a Σ_j ξ_j² W_ij/n,
    // exactly (the profile is quadratic, so there is no O(a h⁴) term). On the lattice the middle sum
    // vanishes by inversion symmetry, the first is the lattice factor L(η) of the table, and the
    // last is the lattice approximation S₂(η) of ∫ξ²W dV = ⅓ ∫r²W dV = 0.3 h². So
    //   ρ̂_i − (1 + a x_i²) L(η) = a S₂(η),  S₂(η) → 0.3 h²,
    // which is VALIDATION.md's "ρ + 0.3 a h²" with the lattice's discreteness made explicit.
    //
    // Checks per η (a = 0.1, so the bias 0.3 a h² = 0.07–0.27 is ≥ 10⁴ times the table's 6-decimal
    // rounding of L times 1 + a x² ≤ 2):
    // (a) the code: L and S₂ are summed here directly over the lattice offsets within 2h, and
    //     ρ̂_i − (1 + a x_i²) L must equal a S₂ at every interior site to 1e-12 ρ̂_i (rounding of a
    //     sum of ~10²–10³ positive terms); L must also match the table (±2e-6) where it has η.
    // (b) the continuum coefficient 0.3: S₂/(0.3 h²) − 1 is the lattice discreteness error of the
    //     second moment. Like L − 1 it is a sum over non-zero reciprocal lattice vectors of (here the
    //     second k-derivative of) the kernel's Fourier transform, so it has no closed form; computed
    //     it is −2.1e-3, −3.1e-3, +5.9e-3, −3.2e-4, +3.6e-4, −3.1e-5 at η = 1, 1.2, 1.5, 2, 2.5, 3,
    //     i.e. 1.5–4 × |L − 1| beyond η = 1.5, decaying with η. Tolerances: 1e-2 at η = 1.5, 1e-3 at
    //     η = 2, 1e-4 at η = 3, an envelope of that decay; at η = 3 this pins the coefficient to
    //     0.3000 ± 0.00003.
    let a = 0.1;
    println!("smoothing bias on sc, ρ = 1 + a x², a = {a}: ρ̂ − (1 + a x²) L(η) vs 0.3 a h²");
    println!("| η | interior | x² max | min, max of ρ̂ − (1+ax²)L | a S₂ (lattice) | 0.3 a h² | S₂/(0.3h²) − 1 | tolerance | L − 1 |");
    for (eta, l_table, tolerance) in [
        (1.5, Some(TABLE[2].1[0]), 1e-2),
        (2.0, Some(TABLE[3].1[0]), 1e-3),
        (3.0, None, 1e-4),
    ] {
        let h = eta; // n = 1
        let m = cells_for(h) + 4; // a few more cells so that x² varies over the interior
        let half = m as f64 / 2.0;
        let bounds = Aabb {
            lo: [-half; 3],
            hi: [half; 3],
        };
        let mut p = lattice_cells(LatticeKind::Sc, [m; 3], bounds).unwrap();
        for (mass, x) in p.mass.iter_mut().zip(&p.position) {
            *mass = 1.0 + a * x[0] * x[0];
        }
        let (rho, _) = production(&M4, &p, &vec![h; p.len()]);
        let inner = interior(&p.position, &bounds, 2.0 * h + MARGIN);
        // S₂ and L by direct summation over integer offsets within 2h.
        let reach = (2.0 * h).ceil() as i64;
        let (mut s2, mut l) = (0.0, 0.0);
        for i in -reach..=reach {
            for j in -reach..=reach {
                for k in -reach..=reach {
                    let (x, y, z) = (i as f64, j as f64, k as f64);
                    let w = M4.w((x * x + y * y + z * z).sqrt(), h);
                    s2 += x * x * w;
                    l += w;
                }
            }
        }
        if let Some(l_table) = l_table {
            assert!(
                (l - l_table).abs() <= 2e-6,
                "lattice sum L = {l} vs table {l_table}"
            );
        }
        let bias = 0.3 * a * h * h;
        let residual: Vec<f64> = inner
            .iter()
            .map(|&i| rho[i] - (1.0 + a * p.position[i][0].powi(2)) * l)
            .collect();
        let lo = residual.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = residual.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let x2_max = inner
            .iter()
            .map(|&i| p.position[i][0].powi(2))
            .fold(0.0, f64::max);
        let moment_error = s2 / (0.3 * h * h) - 1.0;
        println!(
            "| {eta} | {} | {x2_max} | {lo:.10}, {hi:.10} | {:.10} | {bias:.10} | {moment_error:+.2e} | {tolerance:.0e} | {:+.2e} |",
            inner.len(),
            a * s2,
            l - 1.0
        );
        assert!(x2_max >= 4.0, "interior should span x² up to a few");
        for (&i, r) in inner.iter().zip(&residual) {
            assert!(
                (r - a * s2).abs() <= 1e-12 * rho[i],
                "η = {eta}, x = {}: {r} vs a S₂ = {}",
                p.position[i][0],
                a * s2
            );
        }
        assert!(
            moment_error.abs() <= tolerance,
            "η = {eta}: lattice second moment off by {moment_error:e}"
        );
    }
}

#[test]
fn tabulated_m4_density_within_interpolation_bound() {
    // ρ̂_tab − ρ̂ = Σ_j m_j ½ [Δw(q_ij)/h_i³ + Δw(q_ji)/h_j³], Δw = w_tab − w. The documented bound of
    // linear interpolation (kernel.rs, DEFAULT_TABLE_ENTRIES) is |Δw| ≤ Δq²/8 · max|w''| =
    // 3/8 Δq² w(0), and Δw = 0 outside the support, so per particle
    //   |ρ̂_tab − ρ̂|_i ≤ δ_i := 3/8 Δq² w(0) · Σ_j m_j ½ ([r_ij < 2h_i]/h_i³ + [r_ij < 2h_j]/h_j³),
    // computed here by brute force; the test checks |ρ̂_tab − ρ̂| ≤ δ_i (plus 1e-13 relative rounding).
    let bounds = Aabb {
        lo: [0.0; 3],
        hi: [1.0; 3],
    };
    let mut p = uniform_random(4000, bounds, 1.0, 41).unwrap();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(42);
    for m in p.mass.iter_mut() {
        *m *= 0.5 + rng.uniform_f64();
    }
    let tree = Tree::build(&p.position).unwrap();
    let h = exact_smoothing_lengths(&tree, 48, 2.0).unwrap();
    let table = Tabulated::default_for(M4);
    let (exact, _) = production(&M4, &p, &h);
    let (tab, _) = production(&table, &p, &h);
    let dw_max = 3.0 / 8.0 * table.spacing().powi(2) * M4.w_q(0.0);
    let n = p.len();
    let mut worst_rel: f64 = 0.0;
    let mut worst_bound_rel: f64 = 0.0;
    let mut worst_fraction: f64 = 0.0;
    for i in 0..n {
        let mut bound = 0.0;
        for j in 0..n {
            let r = distance2(&p.position[i], &p.position[j]).sqrt();
            let gi = if r < 2.0 * h[i] { h[i].powi(-3) } else { 0.0 };
            let gj = if r < 2.0 * h[j] { h[j].powi(-3) } else { 0.0 };
            bound += p.mass[j] * 0.5 * (gi + gj);
        }
        bound *= dw_max;
        let diff = (tab[i] - exact[i]).abs();
        assert!(
            diff <= bound + 1e-13 * exact[i],
            "particle {i}: |Δρ| = {diff:e} > bound {bound:e}"
        );
        worst_rel = worst_rel.max(diff / exact[i]);
        worst_bound_rel = worst_bound_rel.max(bound / exact[i]);
        worst_fraction = worst_fraction.max(diff / bound);
    }
    println!(
        "m4-table vs m4 density ({} particles, N_N = 48, Δq = {:.3e}): max |Δρ|/ρ = {worst_rel:.3e}, max bound/ρ = {worst_bound_rel:.3e}, max |Δρ|/bound = {worst_fraction:.3}; within 1e-12: {}",
        n,
        table.spacing(),
        worst_rel <= 1e-12
    );
}
