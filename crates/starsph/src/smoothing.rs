//! Smoothing lengths from the neighbour number N_N.
//!
//! Two ways, as in StarCrash / StarSmasher (Rasio & Shapiro 1992, §2.1; Faber 2003):
//!
//! - **exact** ([`exact_smoothing_lengths`]): with d_k the distance from particle i to its k-th
//!   nearest particle, counting i itself as k = 1 (d_1 = 0), set
//!   `support · h_i = ½ (d_N + d_{N+1})`, N = N_N. Then exactly N_N particles (i included) lie
//!   strictly inside the support radius. Where d_N = d_{N+1} (ties, e.g. on a lattice) the support
//!   radius equals that distance and the count strictly inside is smaller than N_N: it is the
//!   number of particles closer than d_N.
//! - **StarCrash update** ([`starcrash_update`]) for runs, where h follows the flow:
//!   `h_new = h_old · ½ [1 + (N_N / N_i)^{1/3}]`, N_i the current gather count.
//!
//! The exact solve walks the tree leaf by leaf: for each leaf it gathers every particle within a
//! trial radius r of the leaf's box, which holds every particle within r of each of the leaf's
//! particles; a particle with at least N_N + 1 candidates within r has its d_N and d_{N+1} exactly,
//! the rest retry with a larger r. The candidates of the leaf's list farther than r from the leaf's
//! box are dropped before the per-particle distances (they cannot be within r of any of its
//! particles).
//!
//! The trial radius either comes from the mean density around the leaf ([`Start::Estimate`]) or,
//! in a run, from the previous step's smoothing lengths ([`Start::Given`]): particle i first
//! searches [`WARM_FACTOR`] · support · h_i^old, since d_{N+1} ≈ support · h (it lies between
//! support · h and 2 support · h) and moves little in one step. The start changes only the cost:
//! h is the exact k-th neighbour distance whatever the start (every radius tried holds all
//! candidates within it, and a particle is solved only once N_N + 1 lie within it), so the
//! results are bit-identical for every start.

use crate::error::{Error, Result};
use crate::math::norm;
use crate::math::Aabb;
use crate::tree::{ranges_len, reserve_for, NeighbourCache, PairRule, Tree, TreeRange};

/// Checks that `neighbours` (N_N) is usable for `particles` particles.
pub fn check_neighbour_number(neighbours: usize, particles: usize) -> Result<()> {
    if neighbours < 2 {
        return Err(Error::InvalidParameter {
            name: "neighbours".into(),
            message: format!("N_N = {neighbours}: must be at least 2"),
        });
    }
    if particles < neighbours + 1 {
        return Err(Error::TooFewParticles {
            particles,
            neighbours,
            needed: neighbours + 1,
        });
    }
    Ok(())
}

/// First trial radius, in units of the density estimate of [`Tree::radius_estimate`].
const RADIUS_FACTOR: f64 = 1.2;

/// A particle first tries this many times the d_{N+1} of the particle solved before it.
const PREVIOUS_FACTOR: f64 = 1.2;

/// A group list is walked for at most this many times the radius of the leaf that asks for it.
const GROUP_FACTOR: f64 = 1.5;

/// With [`Start::Given`], particle i first searches this many times support · h_i of the previous
/// step (d_{N+1} is just above support · h for N_N ≳ 30, and changes by a few per cent in a step).
pub const WARM_FACTOR: f64 = 1.05;

/// Where the exact solve ([`exact_smoothing_lengths_into`]) starts each particle's search. The
/// start changes the cost, never the result.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Start {
    /// From the mean density in the smallest node around the leaf holding about N_N/3 particles
    /// ([`Tree::radius_estimate`]).
    Estimate,
    /// From the smoothing lengths given on entry (the previous step's): [`WARM_FACTOR`] · support
    /// · h_i. A leaf holding an entry not finite and > 0 starts from the estimate.
    Given,
}

/// Buffers of [`exact_smoothing_lengths_into`] kept between calls (the smoothing lengths in tree
/// order), so that a solve on a tree of a size already seen allocates nothing proportional to N.
#[derive(Clone, Debug, Default)]
pub struct SmoothingWorkspace {
    h_tree: Vec<f64>,
    /// d_{N+1} of each particle, tree order.
    reach_tree: Vec<f64>,
}

struct Scratch {
    cache: NeighbourCache,
    ranges: Vec<TreeRange>,
    cx: Vec<f64>,
    cy: Vec<f64>,
    cz: Vec<f64>,
    /// Squared distances as their IEEE bits: for values ≥ 0 (never −0 or NaN here: sums of squares of
    /// finite differences) the order of the bits is the order of the values.
    d2: Vec<u64>,
    pending: Vec<usize>,
    next: Vec<usize>,
    /// d_{N+1} of the last particle solved (∞ before the first).
    previous: f64,
    /// Largest first trial radius among the leaves of the group starting at `group_radius_for`.
    group_radius: f64,
    group_radius_for: Option<usize>,
}

impl Default for Scratch {
    fn default() -> Self {
        Scratch {
            cache: NeighbourCache::default(),
            ranges: Vec::new(),
            cx: Vec::new(),
            cy: Vec::new(),
            cz: Vec::new(),
            d2: Vec::new(),
            pending: Vec::new(),
            next: Vec::new(),
            previous: f64::INFINITY,
            group_radius: 0.0,
            group_radius_for: None,
        }
    }
}

impl Scratch {
    /// Writes to `d2` the squared distances from (xi, yi, zi) of the candidates within
    /// `r2` (branch-free compaction: every distance is written, kept if inside) and returns how
    /// many.
    fn compact(&mut self, xi: f64, yi: f64, zi: f64, r2: f64) -> usize {
        let n = self.cx.len();
        self.d2.resize(n + 1, 0);
        let mut kept = 0usize;
        let (cx, cy, cz) = (&self.cx[..n], &self.cy[..n], &self.cz[..n]);
        let d2 = &mut self.d2[..n + 1];
        for j in 0..n {
            let (dx, dy, dz) = (xi - cx[j], yi - cy[j], zi - cz[j]);
            let q2 = dx * dx + dy * dy + dz * dz;
            // `kept ≤ j < n + 1`: in bounds.
            d2[kept.min(n)] = q2.to_bits();
            kept += (q2 <= r2) as usize;
        }
        self.d2.truncate(kept);
        kept
    }

    /// Copies the positions of the particles in `self.ranges` into the candidate arrays; with
    /// `near = Some((b, r2))` only those whose squared distance to the box `b` is at most `r2`.
    ///
    /// Dropping the others loses no candidate within √r2 of a point of `b`: per axis the box
    /// distance max(lo − x_j, 0, x_j − hi) is at most |x_i − x_j| for lo ≤ x_i ≤ hi also after
    /// rounding (rounding is monotone), and the squares are summed in the same order as in
    /// [`compact`](Self::compact).
    fn load(&mut self, x: &[f64], y: &[f64], z: &[f64], near: Option<(&Aabb, f64)>) {
        self.cx.clear();
        self.cy.clear();
        self.cz.clear();
        match near {
            None => {
                for &(a, b) in &self.ranges {
                    let r = a as usize..b as usize;
                    self.cx.extend_from_slice(&x[r.clone()]);
                    self.cy.extend_from_slice(&y[r.clone()]);
                    self.cz.extend_from_slice(&z[r]);
                }
            }
            Some((bx, r2)) => {
                // Branch-free: every candidate is written, the next one overwrites it unless kept.
                let total = ranges_len(&self.ranges);
                self.cx.resize(total + 1, 0.0);
                self.cy.resize(total + 1, 0.0);
                self.cz.resize(total + 1, 0.0);
                let (cx, cy, cz) = (
                    &mut self.cx[..total + 1],
                    &mut self.cy[..total + 1],
                    &mut self.cz[..total + 1],
                );
                let mut kept = 0usize;
                for &(a, b) in &self.ranges {
                    let r = a as usize..b as usize;
                    for ((&xj, &yj), &zj) in x[r.clone()].iter().zip(&y[r.clone()]).zip(&z[r]) {
                        let k = kept.min(total);
                        cx[k] = xj;
                        cy[k] = yj;
                        cz[k] = zj;
                        kept += (bx.distance2_to_point(&[xj, yj, zj]) <= r2) as usize;
                    }
                }
                self.cx.truncate(kept);
                self.cy.truncate(kept);
                self.cz.truncate(kept);
            }
        }
    }
}

/// Exact smoothing lengths for N_N = `neighbours` (see the module docs), returned in original
/// order. `support` is the kernel support in units of h (2 for M4 and Wendland C4).
///
/// Errors: N_N < 2, fewer than N_N + 1 particles, or a particle whose d_N and d_{N+1} are both 0
/// (N_N + 1 or more coincident particles), which would give h = 0.
pub fn exact_smoothing_lengths(tree: &Tree, neighbours: usize, support: f64) -> Result<Vec<f64>> {
    let mut h = vec![0.0; tree.len()];
    exact_smoothing_lengths_into(
        tree,
        neighbours,
        support,
        Start::Estimate,
        tree.len(),
        &mut SmoothingWorkspace::default(),
        &mut h,
    )?;
    Ok(h)
}

/// [`exact_smoothing_lengths`] into `h` (original order, the tree's length), solving only the
/// particles of original index below `solved` (the others keep their entries: halo copies, which
/// take their source's h afterwards). With [`Start::Given`] the entries of `h` on entry (the
/// previous step's h) set each particle's first search radius; the result does not depend on
/// them. Reuses `workspace`'s buffers.
///
/// # Errors
/// As [`exact_smoothing_lengths`]; [`Error::LengthMismatch`] when `h` is not of the tree's length
/// or `solved` exceeds it. On error the entries of `h` are unspecified.
pub fn exact_smoothing_lengths_into(
    tree: &Tree,
    neighbours: usize,
    support: f64,
    start: Start,
    solved: usize,
    workspace: &mut SmoothingWorkspace,
    h: &mut [f64],
) -> Result<()> {
    solve(tree, neighbours, support, start, solved, workspace, h, None)
}

/// [`exact_smoothing_lengths_into`], also setting `reach[i]` to d_{N+1} of each solved particle i
/// (the distance of its (N_N + 1)-th nearest particle, itself the first: every particle closer
/// than it is one of the N_N that set h). A process holding only part of the particles finds a
/// d_{N+1} at least the true one (fewer candidates), and its h is then exact when every particle
/// within that distance is present.
///
/// # Errors
/// As [`exact_smoothing_lengths_into`]; [`Error::LengthMismatch`] for `reach` of another length.
#[allow(clippy::too_many_arguments)]
pub fn exact_smoothing_lengths_with_reach_into(
    tree: &Tree,
    neighbours: usize,
    support: f64,
    start: Start,
    solved: usize,
    workspace: &mut SmoothingWorkspace,
    h: &mut [f64],
    reach: &mut [f64],
) -> Result<()> {
    crate::error::check_lengths(tree.len(), &[("reach", reach.len())])?;
    solve(
        tree,
        neighbours,
        support,
        start,
        solved,
        workspace,
        h,
        Some(reach),
    )
}

#[allow(clippy::too_many_arguments)]
fn solve(
    tree: &Tree,
    neighbours: usize,
    support: f64,
    start: Start,
    solved: usize,
    workspace: &mut SmoothingWorkspace,
    h: &mut [f64],
    reach: Option<&mut [f64]>,
) -> Result<()> {
    check_neighbour_number(neighbours, tree.len())?;
    for (what, found) in [("smoothing_length", h.len()), ("solved", solved)] {
        if found > tree.len() || (what == "smoothing_length" && found != tree.len()) {
            return Err(Error::LengthMismatch {
                what,
                found,
                expected: tree.len(),
            });
        }
    }
    let order = tree.order();
    let h_tree = &mut workspace.h_tree;
    reserve_for(h_tree, tree.len());
    h_tree.clear();
    h_tree.extend(order.iter().map(|&o| h[o as usize]));
    let reach_tree = &mut workspace.reach_tree;
    reserve_for(reach_tree, tree.len());
    reach_tree.clear();
    reach_tree.resize(tree.len(), 0.0);
    let given = &*h;
    let warm = start == Start::Given;
    let (x, y, z) = tree.coordinates();
    let need = neighbours + 1;
    let diameter = {
        let e = tree.bounds().extent();
        norm(&e)
    };
    // The previous step's search radius of tree particle t, if its h is usable.
    let warm_radius = |t: usize| {
        let r = WARM_FACTOR * support * given[order[t] as usize];
        (r.is_finite() && r > 0.0).then_some(r)
    };
    let first_radius = |l: usize| {
        if warm {
            let (a, b) = tree.leaf_range(l);
            let warm_max = (a as usize..b as usize)
                .map(warm_radius)
                .try_fold(0.0f64, |m, r| r.map(|r| m.max(r)));
            if let Some(r) = warm_max.filter(|&r| r > 0.0) {
                return r;
            }
        }
        let r = tree.radius_estimate(l, need) * RADIUS_FACTOR;
        if r > 0.0 {
            r
        } else {
            diameter * 1e-6
        }
    };
    tree.par_for_each_leaf(
        (&mut h_tree[..], &mut reach_tree[..]),
        &|s: &mut Scratch, leaf, (out, out_reach): (&mut [f64], &mut [f64])| {
            let (start, end) = tree.leaf_range(leaf);
            s.pending.clear();
            s.pending.extend(
                (0..(end - start) as usize)
                    .filter(|&li| (order[start as usize + li] as usize) < solved),
            );
            if s.pending.is_empty() {
                return;
            }
            let mut r = first_radius(leaf);
            // The group's list is walked once for the largest first radius of its leaves.
            let group = tree.group_leaves(leaf);
            if s.group_radius_for != Some(group.start) {
                s.group_radius = group.clone().map(first_radius).fold(0.0, f64::max);
                s.group_radius_for = Some(group.start);
            }
            let leaf_box = tree.leaf_bounds(leaf);
            loop {
                // A spread-out leaf is searched particle by particle, otherwise one list serves all.
                let loose = tree.leaf_is_loose(leaf, r)
                    || !tree.leaf_neighbours_within(
                        leaf,
                        r,
                        s.group_radius.min(GROUP_FACTOR * r),
                        &mut s.cache,
                        &mut s.ranges,
                    );
                let r2 = r * r;
                if !loose {
                    s.load(x, y, z, Some((&leaf_box, r2)));
                }
                s.next.clear();
                let pending = std::mem::take(&mut s.pending);
                for &li in &pending {
                    let t = start as usize + li;
                    let (xi, yi, zi) = (x[t], y[t], z[t]);
                    if loose {
                        tree.particle_neighbours(t, PairRule::Radius(r), &mut s.ranges);
                        s.load(x, y, z, None);
                    }
                    // Try first a smaller radius: the particle's own previous one (warm start), or
                    // the one the previous particle needed (neighbours in tree order are close and
                    // alike); then the full trial radius. All are exact, since the candidates hold
                    // every particle within r.
                    let r_try = match warm_radius(t).filter(|_| warm) {
                        Some(w) => w,
                        None => PREVIOUS_FACTOR * s.previous,
                    };
                    let r_try2 = (r_try * r_try).min(r2);
                    let mut kept = s.compact(xi, yi, zi, r_try2);
                    if kept < need && r_try2 < r2 {
                        kept = s.compact(xi, yi, zi, r2);
                    }
                    if kept < need {
                        s.next.push(li);
                        continue;
                    }
                    // d_N is the N-th smallest (index N − 1), d_{N+1} the next one.
                    let (_, &mut dn2, rest) = s.d2.select_nth_unstable(neighbours - 1);
                    let dn2 = f64::from_bits(dn2);
                    let dn1_2 = f64::from_bits(rest.iter().copied().fold(u64::MAX, u64::min));
                    let dn1 = dn1_2.sqrt();
                    s.previous = dn1;
                    out[li] = 0.5 * (dn2.sqrt() + dn1) / support;
                    out_reach[li] = dn1;
                }
                s.pending = pending;
                if s.next.is_empty() {
                    break;
                }
                std::mem::swap(&mut s.pending, &mut s.next);
                r *= 1.5;
                if r >= diameter {
                    // The next round takes every particle, and there are at least N_N + 1.
                    r = f64::INFINITY;
                }
            }
        },
    );
    tree.scatter_to_original(h_tree, h);
    if let Some(reach) = reach {
        tree.scatter_to_original(reach_tree, reach);
    }
    if let Some(i) = h[..solved].iter().position(|&v| !(v > 0.0)) {
        return Err(Error::InvalidParticle {
            index: i,
            field: "h",
            value: h[i],
            reason: "N_N + 1 or more particles coincide here, so the smoothing length would be 0",
        });
    }
    Ok(())
}

/// The StarCrash smoothing-length update (Rasio & Shapiro 1992, §2.1; StarSmasher):
/// `h_new = h_old · ½ [1 + (N_N / N_i)^{1/3}]`, applied in place. `counts[i]` is the current
/// gather count N_i of particle i (self included, so ≥ 1).
pub fn starcrash_update(
    smoothing_length: &mut [f64],
    counts: &[u32],
    neighbours: usize,
) -> Result<()> {
    if counts.len() != smoothing_length.len() {
        return Err(Error::LengthMismatch {
            what: "counts",
            found: counts.len(),
            expected: smoothing_length.len(),
        });
    }
    if neighbours < 1 {
        return Err(Error::InvalidParameter {
            name: "neighbours".into(),
            message: "must be at least 1".into(),
        });
    }
    let nn = neighbours as f64;
    for (i, (h, &c)) in smoothing_length.iter_mut().zip(counts).enumerate() {
        if c == 0 {
            return Err(Error::InvalidParticle {
                index: i,
                field: "nn",
                value: 0.0,
                reason: "a gather count includes the particle itself, so it cannot be 0",
            });
        }
        *h *= 0.5 * (1.0 + (nn / c as f64).cbrt());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::{distance2, Vec3};

    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (*seed >> 11) as f64 / (1u64 << 53) as f64
    }

    fn brute_h(p: &[Vec3], nn: usize) -> Vec<f64> {
        p.iter()
            .map(|a| {
                let mut d: Vec<f64> = p.iter().map(|b| distance2(a, b).sqrt()).collect();
                d.sort_by(f64::total_cmp);
                0.25 * (d[nn - 1] + d[nn])
            })
            .collect()
    }

    fn sample(n: usize, seed: u64) -> Vec<Vec3> {
        // Background, a tight clump and a sheet: densities differing by 10⁶.
        let mut s = seed;
        (0..n)
            .map(|i| match i % 3 {
                0 => [lcg(&mut s), lcg(&mut s), lcg(&mut s)],
                1 => [
                    0.4 + 1e-2 * lcg(&mut s),
                    0.4 + 1e-2 * lcg(&mut s),
                    0.4 + 1e-2 * lcg(&mut s),
                ],
                _ => [lcg(&mut s), 0.5, lcg(&mut s)],
            })
            .collect()
    }

    #[test]
    fn exact_h_matches_brute_force_and_counts_are_exact() {
        let p = sample(2500, 1);
        let nn = 32;
        let tree = Tree::build_with_leaf_size(&p, 8).unwrap();
        let h = exact_smoothing_lengths(&tree, nn, 2.0).unwrap();
        let want = brute_h(&p, nn);
        for i in 0..p.len() {
            assert_eq!(h[i], want[i], "particle {i}");
            let inside = p
                .iter()
                .filter(|b| distance2(&p[i], b) < (2.0 * h[i]).powi(2))
                .count();
            assert_eq!(inside, nn, "particle {i}");
        }
    }

    #[test]
    fn every_start_gives_the_same_bits() {
        // The start only changes the cost: hints too small, too large, exact, zero or NaN give the
        // bits of the cold solve; a partial solve leaves the other entries alone.
        let p = sample(3000, 2);
        let nn = 40;
        let tree = Tree::build(&p).unwrap();
        let cold = exact_smoothing_lengths(&tree, nn, 2.0).unwrap();
        let mut ws = SmoothingWorkspace::default();
        let mut s = 9u64;
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for scale in [0.3, 0.97, 1.0, 1.05, 3.0] {
            let mut h: Vec<f64> = cold
                .iter()
                .map(|&h| h * scale * (0.9 + 0.2 * lcg(&mut s)))
                .collect();
            h[17] = 0.0;
            h[300] = f64::NAN;
            exact_smoothing_lengths_into(&tree, nn, 2.0, Start::Given, p.len(), &mut ws, &mut h)
                .unwrap();
            assert_eq!(bits(&h), bits(&cold), "scale {scale}");
        }
        let mut h = vec![-1.0; p.len()];
        exact_smoothing_lengths_into(&tree, nn, 2.0, Start::Estimate, 1000, &mut ws, &mut h)
            .unwrap();
        assert_eq!(bits(&h[..1000]), bits(&cold[..1000]));
        assert!(h[1000..].iter().all(|&v| v == -1.0));
        assert!(matches!(
            exact_smoothing_lengths_into(
                &tree,
                nn,
                2.0,
                Start::Estimate,
                1000,
                &mut ws,
                &mut h[1..]
            ),
            Err(Error::LengthMismatch { .. })
        ));
    }

    #[test]
    fn too_few_particles_and_coincident_sets_are_errors() {
        let p: Vec<Vec3> = (0..10).map(|i| [i as f64, 0.0, 0.0]).collect();
        let tree = Tree::build(&p).unwrap();
        assert!(matches!(
            exact_smoothing_lengths(&tree, 10, 2.0),
            Err(Error::TooFewParticles { .. })
        ));
        assert!(matches!(
            exact_smoothing_lengths(&tree, 1, 2.0),
            Err(Error::InvalidParameter { .. })
        ));
        assert!(exact_smoothing_lengths(&tree, 9, 2.0).is_ok());
        let mut q = vec![[0.0; 3]; 20];
        q.push([1.0, 0.0, 0.0]);
        let tree = Tree::build(&q).unwrap();
        assert!(matches!(
            exact_smoothing_lengths(&tree, 8, 2.0),
            Err(Error::InvalidParticle { field: "h", .. })
        ));
    }

    #[test]
    fn starcrash_update_converges_toward_nn() {
        // A relaxed (jittered cubic lattice) distribution; h starts 40% too large.
        let m = 20;
        let mut s = 5u64;
        let a = 1.0 / m as f64;
        let mut p = Vec::new();
        for i in 0..m {
            for j in 0..m {
                for k in 0..m {
                    let jit = |s: &mut u64| 0.1 * a * (lcg(s) - 0.5);
                    p.push([
                        (i as f64 + 0.5) * a + jit(&mut s),
                        (j as f64 + 0.5) * a + jit(&mut s),
                        (k as f64 + 0.5) * a + jit(&mut s),
                    ]);
                }
            }
        }
        let nn = 48usize;
        let h0 = 0.5 * (3.0 * nn as f64 / (4.0 * std::f64::consts::PI)).cbrt() * a * 1.4;
        let mut h = vec![h0; p.len()];
        let interior = |q: &Vec3| q.iter().all(|&c| (0.25..0.75).contains(&c));
        let mut tree = Tree::build(&p).unwrap();
        let mut dev_first = 0.0;
        let mut dev_last = 0.0;
        for it in 0..12 {
            tree.set_smoothing_lengths(&h, 2.0).unwrap();
            let mut counts = vec![0u32; p.len()];
            let mut nb = Vec::new();
            for (i, c) in counts.iter_mut().enumerate() {
                tree.gather_neighbours(i, &mut nb);
                *c = nb.len() as u32;
            }
            let (sum, cnt) = p
                .iter()
                .zip(&counts)
                .filter(|(q, _)| interior(q))
                .fold((0.0, 0usize), |(s, c), (_, &n)| {
                    (s + (n as f64 - nn as f64).abs(), c + 1)
                });
            let dev = sum / cnt as f64 / nn as f64;
            if it == 0 {
                dev_first = dev;
            }
            dev_last = dev;
            starcrash_update(&mut h, &counts, nn).unwrap();
        }
        assert!(dev_first > 0.5, "start should be far off: {dev_first}");
        assert!(
            dev_last < 0.08,
            "mean |N_i − N_N| / N_N in the interior after 12 updates: {dev_last}"
        );
    }

    #[test]
    fn starcrash_update_fixed_point_and_errors() {
        let mut h = vec![1.0, 2.0];
        starcrash_update(&mut h, &[48, 6], 48).unwrap();
        assert_eq!(h[0], 1.0);
        assert!((h[1] - 2.0 * 0.5 * (1.0 + 2.0)).abs() < 1e-15);
        assert!(starcrash_update(&mut h, &[0, 1], 48).is_err());
        assert!(starcrash_update(&mut h, &[1], 48).is_err());
    }
}
