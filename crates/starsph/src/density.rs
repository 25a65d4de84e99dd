//! SPH density by the gather-scatter sum of Rasio & Shapiro (1992) as StarCrash computes it.
//!
//! Faber (2003), eq. (4):
//!
//! ρ_i = Σ_j m_j W̄_ij,   W̄_ij = ½ [W(r_ij, h_i) + W(r_ij, h_j)],
//!
//! the sum running over all j (i itself included). Because neighbourhood is not reflexive
//! (h_i ≠ h_j), StarCrash evaluates it by *gather-scatter*: for each j with r_ij < 2h_i it computes
//! W(r_ij, h_i) once and adds half of it to ρ_i (times m_j) and half to ρ_j (times m_i); the h_j half
//! of ρ_i arrives when i is in turn a neighbour of j. The same pairing keeps the forces antisymmetric.
//!
//! Three implementations, which must agree:
//! - [`density_scatter_reference`]: the literal serial scatter, the reference;
//! - [`density_brute_force`]: the O(N²) symmetrised sum over all pairs;
//! - [`density`]: the production form. Each particle's sum is computed as a gather over every j with
//!   r_ij < 2 max(h_i, h_j) (the pairs that touch i in the scatter), evaluating both halves with
//!   [`density_pair`] exactly as the scatter would (ARCHITECTURE.md, option a). Leaves of the tree are
//!   processed in parallel, each writing only its own particles, and each particle's sum is taken in
//!   an order fixed by the tree alone, so the result is bit-identical for any number of threads.
//!
//! Each also reports the gather count N_i: the particles (i included) with r_ij < 2 h_i.
//!
//! The production form runs on the symmetric pair loop of [`pairs`](crate::pairs) (candidates
//! beyond every support of a leaf dropped, lanes kept; 8-lane sums); [`density_in`] keeps its
//! tree-order buffers in a reusable [`Workspace`].

use crate::error::{check_lengths, Error, Result};
use crate::kernel::Kernel;
use crate::math::{distance2, Vec3};
use crate::pairs::{for_each_row, sum_row, zeroed, Columns, Workspace, X, Y, Z};
use crate::tree::Tree;

/// The pair term of the gather-scatter density (Faber 2003, eq. 4): W(r_ij, h_i) for a pair at
/// distance `r` and `h_inv = 1/h_i`. Half of it, times m_j, goes to ρ_i; half, times m_i, to ρ_j.
#[inline(always)]
pub fn density_pair<K: Kernel>(kernel: &K, r: f64, h_inv: f64) -> f64 {
    kernel.w_q(r * h_inv) * h_inv * h_inv * h_inv
}

fn check_inputs(
    n: usize,
    masses: &[f64],
    smoothing_length: &[f64],
    density: &[f64],
    counts: &[u32],
) -> Result<()> {
    check_lengths(
        n,
        &[
            ("masses", masses.len()),
            ("smoothing_length", smoothing_length.len()),
            ("density", density.len()),
            ("neighbour_count", counts.len()),
        ],
    )?;
    if let Some(i) = smoothing_length
        .iter()
        .position(|&h| !(h > 0.0 && h.is_finite()))
    {
        return Err(Error::InvalidParticle {
            index: i,
            field: "h",
            value: smoothing_length[i],
            reason: "smoothing length must be finite and > 0",
        });
    }
    Ok(())
}

/// The literal serial gather-scatter of Faber (2003): for each i, for each j with r_ij < support·h_i
/// (from the tree's gather query, i itself included), W(r_ij, h_i) is computed once and
/// ½ m_j W goes to ρ_i, ½ m_i W to ρ_j. Writes ρ and the gather counts N_i (original order).
pub fn density_scatter_reference<K: Kernel>(
    kernel: &K,
    positions: &[Vec3],
    masses: &[f64],
    smoothing_length: &[f64],
    density: &mut [f64],
    neighbour_count: &mut [u32],
) -> Result<()> {
    check_inputs(
        positions.len(),
        masses,
        smoothing_length,
        density,
        neighbour_count,
    )?;
    let mut tree = Tree::build(positions)?;
    tree.set_smoothing_lengths(smoothing_length, kernel.support())?;
    density.fill(0.0);
    let mut nb = Vec::new();
    for i in 0..positions.len() {
        tree.gather_neighbours(i, &mut nb);
        neighbour_count[i] = nb.len() as u32;
        let h_inv = 1.0 / smoothing_length[i];
        for &j in &nb {
            let w = density_pair(
                kernel,
                distance2(&positions[i], &positions[j]).sqrt(),
                h_inv,
            );
            density[i] += 0.5 * masses[j] * w;
            density[j] += 0.5 * masses[i] * w;
        }
    }
    Ok(())
}

/// The O(N²) symmetrised sum ρ_i = Σ_j m_j ½ [W(r_ij, h_i) + W(r_ij, h_j)] over all pairs, and the
/// gather counts; a test oracle for small N.
pub fn density_brute_force<K: Kernel>(
    kernel: &K,
    positions: &[Vec3],
    masses: &[f64],
    smoothing_length: &[f64],
    density: &mut [f64],
    neighbour_count: &mut [u32],
) -> Result<()> {
    check_inputs(
        positions.len(),
        masses,
        smoothing_length,
        density,
        neighbour_count,
    )?;
    for i in 0..positions.len() {
        let hi = smoothing_length[i];
        let mut rho = 0.0;
        let mut count = 0;
        for j in 0..positions.len() {
            let r2 = distance2(&positions[i], &positions[j]);
            let r = r2.sqrt();
            rho += masses[j] * 0.5 * (kernel.w(r, hi) + kernel.w(r, smoothing_length[j]));
            if r < kernel.support_radius(hi) {
                count += 1;
            }
        }
        density[i] = rho;
        neighbour_count[i] = count;
    }
    Ok(())
}

// Columns of the density loop after x, y, z (see `pairs`): m and 1/h.
const M: usize = 3;
const H_INV: usize = 4;
const COLUMNS: usize = 5;

/// One candidate's terms of the density row of particle i: m_j [W(r_ij, h_i) + W(r_ij, h_j)]
/// (twice its share of ρ_i, Faber 2003, eq. 4, as two [`density_pair`] halves) and whether j is
/// in the gather of i (1 if r_ij² < `support2_i`, else 0), for r_ij² = `r2`. Shared by [`density`] and the
/// fused pass of [`hydro`](crate::hydro), so that both take the same bits.
#[inline(always)]
pub(crate) fn density_term<K: Kernel>(
    kernel: &K,
    r2: f64,
    h_inv_i: f64,
    h_inv_j: f64,
    m_j: f64,
    support2_i: f64,
) -> [f64; 2] {
    let r = r2.sqrt();
    let w = density_pair(kernel, r, h_inv_i) + density_pair(kernel, r, h_inv_j);
    [m_j * w, (r2 < support2_i) as u32 as f64]
}

/// The columns of the density loop in tree order: x, y, z, m, 1/h.
fn density_columns(a: &mut Columns, tree: &Tree, masses: &[f64], smoothing_length: &[f64]) {
    a.reset(tree, COLUMNS);
    a.set(M, tree, |i| masses[i]);
    a.set(H_INV, tree, |i| 1.0 / smoothing_length[i]);
}

/// Sum over the candidates `c` of m_j [W(r_ij,h_i) + W(r_ij,h_j)] and the count of j with
/// r_ij² < `support2_i`, for particle t (tree order) of the columns `a`, in the lanes of
/// [`sum_row`]: the result depends only on the candidate order.
#[inline(always)]
fn row<K: Kernel>(kernel: &K, c: &Columns, a: &Columns, t: usize, support2_i: f64) -> (f64, u32) {
    let (xi, yi, zi) = (a.column(X)[t], a.column(Y)[t], a.column(Z)[t]);
    let h_inv_i = a.column(H_INV)[t];
    let ([sum, count], [], []) = sum_row::<COLUMNS, 2, 0, 0>(c, |j| {
        let (dx, dy, dz) = (xi - j(X), yi - j(Y), zi - j(Z));
        let r2 = dx * dx + dy * dy + dz * dz;
        (
            density_term(kernel, r2, h_inv_i, j(H_INV), j(M), support2_i),
            [],
            [],
        )
    });
    (sum, count as u32)
}

/// The production gather-scatter density (see the module docs): ρ and the gather counts N_i, in
/// original order, for the particles the `tree` was built on. Parallel on the current rayon pool;
/// bit-identical for any number of threads. Sets the tree's smoothing lengths to `smoothing_length`.
///
/// # Errors
/// [`Error::LengthMismatch`] for a slice not of the tree's length; [`Error::InvalidParticle`]
/// naming `h` for a smoothing length that is not finite and > 0.
pub fn density<K: Kernel>(
    kernel: &K,
    tree: &mut Tree,
    masses: &[f64],
    smoothing_length: &[f64],
    density: &mut [f64],
    neighbour_count: &mut [u32],
) -> Result<()> {
    density_in(
        &mut Workspace::new(),
        kernel,
        tree,
        masses,
        smoothing_length,
        density,
        neighbour_count,
    )
}

/// [`density`] with its tree-order columns and outputs in `ws`: no N-sized allocation when `ws`
/// is reused (the same bits as [`density`]).
///
/// # Errors
/// As [`density`].
pub fn density_in<K: Kernel>(
    ws: &mut Workspace,
    kernel: &K,
    tree: &mut Tree,
    masses: &[f64],
    smoothing_length: &[f64],
    density: &mut [f64],
    neighbour_count: &mut [u32],
) -> Result<()> {
    let n = tree.len();
    check_inputs(n, masses, smoothing_length, density, neighbour_count)?;
    tree.set_smoothing_lengths(smoothing_length, kernel.support())?;
    let tree = &*tree;
    let Workspace {
        columns: a,
        sums,
        counts,
        ..
    } = ws;
    density_columns(a, tree, masses, smoothing_length);
    let a = &*a;
    let (rho_t, count_t) = (zeroed(&mut sums[0], n), zeroed(counts, n));
    let support = tree.support_radii();
    for_each_row(
        tree,
        a,
        (&mut rho_t[..], &mut count_t[..]),
        &|c, t, o, (rho, cnt): &mut (&mut [f64], &mut [u32])| {
            let (sum, count) = row(kernel, c, a, t, support[t] * support[t]);
            rho[o] = 0.5 * sum;
            cnt[o] = count;
        },
    );
    tree.scatter_to_original(rho_t, density);
    tree.scatter_to_original(count_t, neighbour_count);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::M4;
    use crate::pairs::Picks;
    use crate::smoothing::exact_smoothing_lengths;
    use crate::tree::{PairRule, LEAF_LIST_LIMIT};

    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (*seed >> 11) as f64 / (1u64 << 53) as f64
    }

    fn clustered(n: usize, seed: u64) -> (Vec<Vec3>, Vec<f64>) {
        let mut s = seed;
        let mut p = Vec::new();
        let mut m = Vec::new();
        for i in 0..n {
            p.push(match i % 3 {
                0 => [lcg(&mut s), lcg(&mut s), lcg(&mut s)],
                1 => [
                    0.3 + 1e-3 * lcg(&mut s),
                    0.3 + 1e-3 * lcg(&mut s),
                    0.3 + 1e-3 * lcg(&mut s),
                ],
                _ => [lcg(&mut s), 0.5 + 1e-4 * lcg(&mut s), lcg(&mut s)],
            });
            m.push(0.5 + lcg(&mut s));
        }
        (p, m)
    }

    fn run_all(p: &[Vec3], m: &[f64], h: &[f64]) -> [(Vec<f64>, Vec<u32>); 3] {
        let n = p.len();
        let mut out = [
            (vec![0.0; n], vec![0; n]),
            (vec![0.0; n], vec![0; n]),
            (vec![0.0; n], vec![0; n]),
        ];
        let mut tree = Tree::build(p).unwrap();
        density(&M4, &mut tree, m, h, &mut out[0].0, &mut out[0].1).unwrap();
        density_scatter_reference(&M4, p, m, h, &mut out[1].0, &mut out[1].1).unwrap();
        density_brute_force(&M4, p, m, h, &mut out[2].0, &mut out[2].1).unwrap();
        out
    }

    #[test]
    fn production_matches_scatter_and_brute_force_on_clustered_data() {
        let (p, m) = clustered(3000, 3);
        let tree = Tree::build(&p).unwrap();
        let mut h = exact_smoothing_lengths(&tree, 40, 2.0).unwrap();
        // Perturb h so that neighbourhoods are far from reflexive.
        let mut s = 99u64;
        for v in h.iter_mut() {
            *v *= 0.5 + 1.5 * lcg(&mut s);
        }
        let [fast, scatter, brute] = run_all(&p, &m, &h);
        for i in 0..p.len() {
            assert!(
                (fast.0[i] - scatter.0[i]).abs() <= 1e-13 * scatter.0[i],
                "{i}: {} vs {}",
                fast.0[i],
                scatter.0[i]
            );
            assert!(
                (fast.0[i] - brute.0[i]).abs() <= 1e-13 * brute.0[i],
                "{i}: {} vs {}",
                fast.0[i],
                brute.0[i]
            );
            assert_eq!(fast.1[i], scatter.1[i]);
            assert_eq!(fast.1[i], brute.1[i]);
        }
    }

    #[test]
    fn exact_h_gives_nn_gather_counts() {
        let (p, m) = clustered(2000, 8);
        let mut tree = Tree::build(&p).unwrap();
        let h = exact_smoothing_lengths(&tree, 48, 2.0).unwrap();
        let (mut rho, mut cnt) = (vec![0.0; p.len()], vec![0; p.len()]);
        density(&M4, &mut tree, &m, &h, &mut rho, &mut cnt).unwrap();
        assert!(cnt.iter().all(|&c| c == 48));
    }

    #[test]
    fn uniform_h_equals_plain_gather_sum() {
        let (p, m) = clustered(1500, 4);
        let h = vec![0.03; p.len()];
        let mut tree = Tree::build(&p).unwrap();
        let (mut rho, mut cnt) = (vec![0.0; p.len()], vec![0; p.len()]);
        density(&M4, &mut tree, &m, &h, &mut rho, &mut cnt).unwrap();
        for i in 0..p.len() {
            let plain: f64 = (0..p.len())
                .map(|j| m[j] * M4.w(distance2(&p[i], &p[j]).sqrt(), 0.03))
                .sum();
            assert!((rho[i] - plain).abs() <= 1e-13 * plain);
        }
    }

    #[test]
    fn mass_is_conserved_by_the_scatter() {
        // Σ_i ρ_i/… is not a conserved quantity, but the scatter adds each W to both ends with the
        // other's mass, so Σ_i m_i ρ_i equals Σ_i Σ_j m_i m_j W̄_ij computed pairwise.
        let (p, m) = clustered(800, 5);
        let h: Vec<f64> = (0..p.len())
            .map(|i| 0.02 + 0.001 * (i % 17) as f64)
            .collect();
        let [fast, _, _] = run_all(&p, &m, &h);
        let lhs: f64 = (0..p.len()).map(|i| m[i] * fast.0[i]).sum();
        let mut rhs = 0.0;
        for i in 0..p.len() {
            for j in 0..p.len() {
                let r = distance2(&p[i], &p[j]).sqrt();
                rhs += m[i] * m[j] * 0.5 * (M4.w(r, h[i]) + M4.w(r, h[j]));
            }
        }
        assert!((lhs - rhs).abs() <= 1e-12 * rhs);
    }

    #[test]
    fn bit_identical_for_one_and_two_threads() {
        let (p, m) = clustered(60_000, 6);
        let go = |threads: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| {
                    let mut tree = Tree::build(&p).unwrap();
                    let h = exact_smoothing_lengths(&tree, 48, 2.0).unwrap();
                    let (mut rho, mut cnt) = (vec![0.0; p.len()], vec![0; p.len()]);
                    density(&M4, &mut tree, &m, &h, &mut rho, &mut cnt).unwrap();
                    (h, rho, cnt)
                })
        };
        let (h1, r1, c1) = go(1);
        let (h2, r2, c2) = go(2);
        let (h3, r3, c3) = go(3);
        assert!(h1.iter().zip(&h2).all(|(a, b)| a.to_bits() == b.to_bits()));
        assert!(r1.iter().zip(&r2).all(|(a, b)| a.to_bits() == b.to_bits()));
        assert!(r1.iter().zip(&r3).all(|(a, b)| a.to_bits() == b.to_bits()));
        assert_eq!(c1, c2);
        assert_eq!(h1, h3);
        assert_eq!(c1, c3);
    }

    #[test]
    fn plummer_halo_takes_the_per_particle_paths_and_stays_exact() {
        // A Plummer sphere: sparse halo leaves whose boxes and supports are far larger than any of
        // their particles needs, so both per-particle fallbacks (LEAF_LIST_LIMIT, mixed supports)
        // run. h is checked against independent best-first k-nearest searches and ρ against the
        // literal scatter.
        let p = crate::setup::clustered::plummer(30_000, 0.1, 100.0, 1.0, 12)
            .unwrap()
            .position;
        let m: Vec<f64> = (0..p.len()).map(|i| 1.0 + (i % 5) as f64).collect();
        let mut tree = Tree::build(&p).unwrap();
        let nn = 48;
        let h = exact_smoothing_lengths(&tree, nn, 2.0).unwrap();
        for i in (0..p.len()).step_by(97) {
            let near = tree.nearest(&p[i], nn + 1);
            assert_eq!(h[i], 0.25 * (near[nn - 1].0 + near[nn].0), "h of {i}");
        }
        let (mut rho, mut cnt) = (vec![0.0; p.len()], vec![0; p.len()]);
        density(&M4, &mut tree, &m, &h, &mut rho, &mut cnt).unwrap();
        let (mut rho_ref, mut cnt_ref) = (vec![0.0; p.len()], vec![0; p.len()]);
        density_scatter_reference(&M4, &p, &m, &h, &mut rho_ref, &mut cnt_ref).unwrap();
        for i in 0..p.len() {
            assert!((rho[i] - rho_ref[i]).abs() <= 1e-13 * rho_ref[i], "{i}");
        }
        assert!(cnt.iter().all(|&c| c as usize == nn));
        let mut ranges = Vec::new();
        let (mut mixed, mut long) = (0, 0);
        for l in 0..tree.leaf_count() {
            mixed += tree.leaf_needs_particle_lists(l) as usize;
            tree.leaf_neighbours(l, PairRule::Symmetric, &mut ranges);
            long += (crate::tree::ranges_len(&ranges) > LEAF_LIST_LIMIT) as usize;
        }
        assert!(
            mixed > 0 && long > 0,
            "fallbacks not exercised: {mixed} mixed, {long} long lists"
        );
    }

    #[test]
    fn dropping_the_far_candidates_keeps_every_density_row_bit_for_bit() {
        // The production pass drops, per leaf, the candidates beyond every support (as the hydro
        // passes do) with lanes kept: every row over the kept candidates equals, bit for bit, the
        // row over the leaf's full candidate list.
        let (p, m) = clustered(6000, 10);
        let mut tree = Tree::build(&p).unwrap();
        let mut h = exact_smoothing_lengths(&tree, 40, 2.0).unwrap();
        let mut s = 7u64;
        for v in h.iter_mut() {
            *v *= 0.5 + 1.5 * lcg(&mut s);
        }
        tree.set_smoothing_lengths(&h, M4.support()).unwrap();
        let mut a = Columns::default();
        density_columns(&mut a, &tree, &m, &h);
        let support = tree.support_radii();
        let (mut ranges, mut picks) = (Vec::new(), Picks::default());
        let (mut full, mut near) = (Columns::default(), Columns::default());
        let (mut all, mut kept) = (0, 0);
        for leaf in 0..tree.leaf_count() {
            tree.leaf_neighbours(leaf, PairRule::Symmetric, &mut ranges);
            full.load_all(&a, &ranges, &tree, leaf, &mut picks);
            near.load_near_leaf(&a, &ranges, &tree, leaf, &mut picks);
            all += full.len();
            kept += near.len();
            let (start, end) = tree.leaf_range(leaf);
            for t in start as usize..end as usize {
                let s2 = support[t] * support[t];
                let (x, y) = (row(&M4, &full, &a, t, s2), row(&M4, &near, &a, t, s2));
                assert_eq!((x.0.to_bits(), x.1), (y.0.to_bits(), y.1), "ρ, N of {t}");
            }
        }
        assert!(kept < all, "{kept} of {all} candidates kept: none dropped");
    }

    #[test]
    fn workspace_reuse_gives_the_same_bits_without_reallocating() {
        let (p, m) = clustered(5000, 12);
        let mut tree = Tree::build(&p).unwrap();
        let h = exact_smoothing_lengths(&tree, 48, 2.0).unwrap();
        let n = p.len();
        let (mut rho, mut cnt) = (vec![0.0; n], vec![0; n]);
        density(&M4, &mut tree, &m, &h, &mut rho, &mut cnt).unwrap();
        let mut ws = Workspace::new();
        let (mut rho2, mut cnt2) = (vec![0.0; n], vec![0; n]);
        density_in(&mut ws, &M4, &mut tree, &m, &h, &mut rho2, &mut cnt2).unwrap();
        let ptrs = (ws.columns.column(M).as_ptr(), ws.sums[0].as_ptr());
        let h2: Vec<f64> = h.iter().map(|h| 1.1 * h).collect();
        density_in(&mut ws, &M4, &mut tree, &m, &h2, &mut rho2, &mut cnt2).unwrap();
        density_in(&mut ws, &M4, &mut tree, &m, &h, &mut rho2, &mut cnt2).unwrap();
        assert_eq!(ptrs, (ws.columns.column(M).as_ptr(), ws.sums[0].as_ptr()));
        assert!(rho
            .iter()
            .zip(&rho2)
            .all(|(a, b)| a.to_bits() == b.to_bits()));
        assert_eq!(cnt, cnt2);
    }

    #[test]
    fn bad_h_is_an_error() {
        let p = vec![[0.0; 3], [1.0, 0.0, 0.0]];
        let mut tree = Tree::build(&p).unwrap();
        let (mut rho, mut cnt) = (vec![0.0; 2], vec![0; 2]);
        let err = density(
            &M4,
            &mut tree,
            &[1.0, 1.0],
            &[1.0, -1.0],
            &mut rho,
            &mut cnt,
        )
        .unwrap_err();
        assert!(matches!(
            err,
            Error::InvalidParticle {
                index: 1,
                field: "h",
                ..
            }
        ));
        let err = density(&M4, &mut tree, &[1.0], &[1.0, 1.0], &mut rho, &mut cnt).unwrap_err();
        assert!(matches!(err, Error::LengthMismatch { what: "masses", .. }));
    }
}
