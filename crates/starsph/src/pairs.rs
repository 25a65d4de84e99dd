//! The symmetric pair loop: one parallel, deterministic loop over the neighbour pairs of every
//! particle, on which every SPH sum of the library is written (the density of
//! [`density`](crate::density::density), and the fused density-and-gradient, velocity-gradient and
//! force passes of [`hydro`](crate::hydro)).
//!
//! A pass sums, for each particle i, a pair term over every j with r_ij < max(s_i, s_j), s = the
//! support radius (the symmetric neighbourhood of the gather-scatter sums, Faber 2003, eq. 4; the
//! forces of Rasio & Shapiro 1992). The loop is built from:
//!
//! - `Columns`: the per-particle quantities the pair term reads, as a struct of arrays in tree
//!   order (columns `X`, `Y`, `Z` are the positions; each pass names its other columns),
//!   filled in place from the caller's arrays in original order;
//! - `for_each_row`: the leaves of the tree in parallel ([`Tree::par_for_each_leaf`]), each writing
//!   only its own particles. A leaf's symmetric candidate list (the leaves that may hold a
//!   neighbour of one of its particles) is copied into contiguous columns, its candidates beyond
//!   every support of the leaf dropped, each kept one in the lane of its key
//!   (`Columns::load_near`: key mod `LANES`, the key being the tree index, or for a tree of a
//!   part of the particles their index in the whole set's tree, [`Tree::keys`]); where the
//!   leaf needs per-particle lists (mixed supports, or a list longer than [`LEAF_LIST_LIMIT`])
//!   each particle gets its own, loaded the same way;
//! - `sum_row`: one particle's sum over the candidates, split over `LANES` = 8 accumulators (the
//!   candidate at position o of the list goes to lane o mod `LANES`, each lane summed in list
//!   order), the lanes then combined in lane order. A pass's pair term returns its values as
//!   const-size arrays: two groups of sums and one of maxima, each group's lanes an array of
//!   `[f64; LANES]` (counts summed as `f64`, exact). The loop is branch-free so that it vectorises;
//! - [`Workspace`]: the tree-order columns and output buffers of a pass, kept between calls so
//!   that a caller that reuses it makes no N-sized allocation in the passes.
//!
//! Every sum depends only on the particle's neighbours and their keys (each lane adds its terms in
//! key order), never on the thread that computes it nor on which other candidates the tree
//! listed: the passes are bit-identical for any number of threads, and on a process's share of
//! the particles with its halo they give the whole set's bits.
//!
//! Dependencies: [`math`](crate::math), [`tree`](crate::tree).

use rayon::prelude::*;

use crate::math::{Aabb, Vec3};
use crate::tree::{
    ranges_len, LeafOutput, NeighbourCache, PairRule, Tree, TreeRange, LEAF_LIST_LIMIT,
};

/// Lanes of the multi-accumulator sums (each lane sums its own subsequence of the candidates in
/// order; the lanes are combined in a fixed order, so the result depends only on the candidates).
pub(crate) const LANES: usize = 8;

/// The most columns a pass may use.
pub(crate) const MAX_COLUMNS: usize = 15;

/// Column of the x coordinate (every pass).
pub(crate) const X: usize = 0;
/// Column of the y coordinate (every pass).
pub(crate) const Y: usize = 1;
/// Column of the z coordinate (every pass).
pub(crate) const Z: usize = 2;

/// A candidate j is kept for a leaf if its distance² to the leaf's box is below this ·
/// max(reach, s_j)², reach the largest support radius in the leaf: a margin over rounding, so
/// that every pair with a non-zero kernel term is kept.
const KEEP_MARGIN: f64 = 1.0 + 1e-9;

/// Per-particle columns: in tree order for the whole set, or one leaf's candidates copied
/// contiguously. The first `width` columns are in use.
#[derive(Debug)]
pub(crate) struct Columns {
    col: [Vec<f64>; MAX_COLUMNS],
    width: usize,
}

impl Default for Columns {
    fn default() -> Self {
        Columns {
            col: std::array::from_fn(|_| Vec::new()),
            width: 0,
        }
    }
}

/// Sets `dst` to `f(i)` for each particle of `tree` in tree order, i its original index; keeps
/// the capacity of `dst`.
pub(crate) fn gather_tree_order<T: Send>(
    dst: &mut Vec<T>,
    tree: &Tree,
    f: impl Fn(usize) -> T + Sync + Send,
) {
    dst.clear();
    dst.par_extend(tree.order().par_iter().map(|&o| f(o as usize)));
}

/// `v` cleared and resized to `n` default values (keeping its capacity), as a slice.
pub(crate) fn zeroed<T: Copy + Default>(v: &mut Vec<T>, n: usize) -> &mut [T] {
    v.clear();
    v.resize(n, T::default());
    v
}

impl Columns {
    /// Number of particles (rows).
    #[inline(always)]
    pub(crate) fn len(&self) -> usize {
        self.col[X].len()
    }

    /// Column `q`.
    #[inline(always)]
    pub(crate) fn column(&self, q: usize) -> &[f64] {
        &self.col[q]
    }

    /// Starts the columns of a pass with `width` columns on `tree`: columns x, y, z from the tree;
    /// the others are then set with [`Columns::set`].
    pub(crate) fn reset(&mut self, tree: &Tree, width: usize) {
        self.width = width.clamp(3, MAX_COLUMNS);
        let (x, y, z) = tree.coordinates();
        for (dst, src) in self.col.iter_mut().zip([x, y, z]) {
            dst.clear();
            dst.extend_from_slice(src);
        }
    }

    /// Sets column `q` to `f(i)` of each particle in tree order, i its original index.
    pub(crate) fn set(&mut self, q: usize, tree: &Tree, f: impl Fn(usize) -> f64 + Sync + Send) {
        gather_tree_order(&mut self.col[q], tree, f);
    }

    /// Copies the particles of `ranges` of `source` (tree order) that may interact with some
    /// particle inside `bounds` whose support radius is at most `reach` (a leaf's box and largest
    /// support, or one particle's point and support) into these columns, each in its lane.
    ///
    /// A leaf's candidate list (the leaves whose boxes may hold a neighbour of one of its
    /// particles) holds about 450 particles at N_N = 48, of which about 60 interact with any one
    /// particle. The candidates j beyond both supports for every particle inside `bounds`
    /// (distance to the box ≥ max(reach, s_j)) have pair terms that are all exactly zero, and are
    /// dropped. Every other one goes to the lane of its key ([`Tree::keys`], the tree index
    /// for a tree of the whole set): row k·[`LANES`] + key mod [`LANES`], k its rank among the kept
    /// candidates of its lane in list (tree) order. Shorter lanes are padded with a candidate
    /// whose terms are exactly zero: a dropped one, or where none was dropped a copy of the
    /// first candidate moved along x beyond every support. Each lane then adds the non-zero terms
    /// of its keys in key order: the sum of each particle depends only on the set of its
    /// neighbours and their keys, not on which other candidates the tree listed, so a tree of a
    /// part of the particles with the whole set's keys gives the bits of the whole set's tree.
    pub(crate) fn load_near(
        &mut self,
        source: &Columns,
        ranges: &[TreeRange],
        tree: &Tree,
        bounds: &Aabb,
        reach: f64,
        picks: &mut Picks,
    ) {
        self.load_lanes(source, ranges, tree, bounds, reach, false, picks);
    }

    /// The candidates of leaf `leaf`, every one kept, in the lanes of [`Columns::load_near`]:
    /// the reference the dropping is checked against.
    #[cfg(test)]
    pub(crate) fn load_all(
        &mut self,
        source: &Columns,
        ranges: &[TreeRange],
        tree: &Tree,
        leaf: usize,
        picks: &mut Picks,
    ) {
        let (bounds, reach) = (tree.leaf_bounds(leaf), tree.leaf_reach(leaf));
        self.load_lanes(source, ranges, tree, &bounds, reach, true, picks);
    }

    /// [`Columns::load_near`] of the leaf `leaf` (tests).
    #[cfg(test)]
    pub(crate) fn load_near_leaf(
        &mut self,
        source: &Columns,
        ranges: &[TreeRange],
        tree: &Tree,
        leaf: usize,
        picks: &mut Picks,
    ) {
        let (bounds, reach) = (tree.leaf_bounds(leaf), tree.leaf_reach(leaf));
        self.load_near(source, ranges, tree, &bounds, reach, picks);
    }

    /// [`Columns::load_near`], keeping every candidate when `keep_all`.
    #[allow(clippy::too_many_arguments)]
    fn load_lanes(
        &mut self,
        source: &Columns,
        ranges: &[TreeRange],
        tree: &Tree,
        bounds: &Aabb,
        reach: f64,
        keep_all: bool,
        picks: &mut Picks,
    ) {
        let support = tree.support_radii();
        let keys = tree.keys();
        let (x, y, z) = (&source.col[X], &source.col[Y], &source.col[Z]);
        picks.candidates.clear();
        picks.keep.clear();
        for &(b, e) in ranges {
            let r = b as usize..e as usize;
            picks.candidates.extend(b..e);
            let near = x[r.clone()]
                .iter()
                .zip(&y[r.clone()])
                .zip(&z[r.clone()])
                .zip(&support[r])
                .map(|(((&xj, &yj), &zj), &s_j)| {
                    let d = |lo: f64, p: f64, hi: f64| (lo - p).max(0.0).max(p - hi);
                    let (dx, dy, dz) = (
                        d(bounds.lo[0], xj, bounds.hi[0]),
                        d(bounds.lo[1], yj, bounds.hi[1]),
                        d(bounds.lo[2], zj, bounds.hi[2]),
                    );
                    let s = reach.max(s_j);
                    (keep_all || dx * dx + dy * dy + dz * dz < KEEP_MARGIN * (s * s)) as u8
                });
            picks.keep.extend(near);
        }
        let (count, rows) = match keys {
            None => place(picks, |t| t as usize % LANES),
            Some(key) => place(picks, |t| key[t as usize] as usize % LANES),
        };
        let dropped = picks.keep.contains(&0);
        let first = picks.candidates.first().map_or(0, |&c| c);
        self.width = source.width;
        // Whole rows of LANES (a length the copy loop is unrolled for).
        let picked = &picks.rows[..rows * LANES];
        for (dst, src) in self.col.iter_mut().zip(&source.col).take(source.width) {
            dst.clear();
            dst.extend(picked.iter().map(|&t| src[t as usize]));
        }
        if !dropped {
            // The far copy of the first candidate: beyond reach and its own support from every
            // point of `bounds` (by twice both, and by |x| so that the shift is not lost to
            // rounding).
            let hi = bounds.hi[0];
            let s_first = support.get(first as usize).copied().unwrap_or(0.0);
            let far_x = hi + (2.0 * (reach + s_first) + 1.0 + hi.abs());
            let x_rows = &mut self.col[X];
            for (l, &n) in count.iter().enumerate() {
                for k in n..rows {
                    if let Some(v) = x_rows.get_mut(k * LANES + l) {
                        *v = far_x;
                    }
                }
            }
        }
    }

    /// The first `C` columns of candidates `o..o + LANES` as arrays (so that the lane loops need
    /// no bounds checks); `None` past the last whole chunk.
    #[inline(always)]
    fn lanes<const C: usize>(&self, o: usize) -> Option<[&[f64; LANES]; C]> {
        let mut out = [&[0.0; LANES]; C];
        for (dst, col) in out.iter_mut().zip(&self.col) {
            *dst = col.get(o..)?.first_chunk::<LANES>()?;
        }
        Some(out)
    }
}

/// Fills `picks.rows` from its candidates and keep flags: kept candidate c to row
/// k·[`LANES`] + `lane(c)`, k its rank among the kept of its lane; the rows past a lane's last kept
/// candidate hold a dropped candidate, or where none was dropped the first candidate. Returns the
/// kept count of each lane and the number of rows. Branch-free (each candidate is written to the
/// next free row of its lane, which a later kept candidate of the lane overwrites when this one
/// is dropped).
#[inline(always)]
fn place(picks: &mut Picks, lane: impl Fn(u32) -> usize) -> ([usize; LANES], usize) {
    let mut count = [0usize; LANES];
    for (&c, &k) in picks.candidates.iter().zip(&picks.keep) {
        count[lane(c)] += k as usize;
    }
    let rows = count.iter().copied().max().unwrap_or(0);
    let pad = match picks.keep.iter().position(|&k| k == 0) {
        Some(o) => picks.candidates[o],
        None => picks.candidates.first().map_or(0, |&c| c),
    };
    picks.rows.clear();
    picks.rows.resize((rows + 1) * LANES, pad);
    let mut next = [0usize; LANES];
    for (&c, &k) in picks.candidates.iter().zip(&picks.keep) {
        let l = lane(c);
        if let Some(slot) = picks.rows.get_mut(next[l] * LANES + l) {
            *slot = c;
        }
        next[l] += k as usize;
    }
    // A dropped candidate written past its lane's kept ones may sit in the spare last row, or in
    // a padding row (where its terms are zero, as every pad's).
    picks.rows.truncate(rows * LANES);
    (count, rows)
}

/// Scratch space of [`Columns::load_near`].
#[derive(Debug, Default)]
pub(crate) struct Picks {
    /// Tree indices of the full candidate list.
    candidates: Vec<u32>,
    /// Whether each candidate is kept.
    keep: Vec<u8>,
    /// Tree index of each row of the kept list.
    rows: Vec<u32>,
}

/// Reads column q of one candidate: the argument of the pair terms of [`sum_row`] (a reference
/// to a closure, which the inlined loop resolves to direct loads).
pub(crate) type Candidate<'a> = &'a dyn Fn(usize) -> f64;

/// One particle's row of a pass: `term(j)` over the candidates `c` (`j(q)` column q < `C` of a
/// candidate) returns two groups of values to add (`A` and `B` of them) and `X` values to take
/// the maximum of (with 0); the candidate at position o goes to lane o mod [`LANES`], each lane
/// accumulates in candidate order, and the lanes are combined in lane order (lane 0 first): the
/// result depends only on the candidate order, and a candidate whose terms are all exactly zero
/// (a pair beyond both supports) may be left out, or added, anywhere in its lane. Counts are
/// summed as `f64`, exact below 2⁵³.
///
/// Each group's lanes are an array of `[f64; LANES]` of its own, so that the lane loop
/// vectorises (one array for many components can keep it scalar, as for the fused
/// density-and-gradient pass: hence two groups of sums).
#[inline(always)]
pub(crate) fn sum_row<const C: usize, const A: usize, const B: usize, const X: usize>(
    c: &Columns,
    term: impl Fn(Candidate) -> Terms<A, B, X>,
) -> Terms<A, B, X> {
    let mut sums_a = [[0.0f64; LANES]; A];
    let mut sums_b = [[0.0f64; LANES]; B];
    let mut maxima = [[0.0f64; LANES]; X];
    #[inline(always)]
    fn add<const N: usize>(lanes: &mut [[f64; LANES]; N], l: usize, terms: [f64; N]) {
        for (lane, t) in lanes.iter_mut().zip(terms) {
            lane[l] += t;
        }
    }
    let n = c.len();
    let chunks = n / LANES;
    for k in 0..chunks {
        let Some(j) = c.lanes::<C>(k * LANES) else {
            break;
        };
        for l in 0..LANES {
            let (a, b, x) = term(&|q| j[q][l]);
            add(&mut sums_a, l, a);
            add(&mut sums_b, l, b);
            for (lane, t) in maxima.iter_mut().zip(x) {
                lane[l] = lane[l].max(t);
            }
        }
    }
    for (l, o) in (chunks * LANES..n).enumerate() {
        let (a, b, x) = term(&|q| c.col[q][o]);
        add(&mut sums_a, l, a);
        add(&mut sums_b, l, b);
        for (lane, t) in maxima.iter_mut().zip(x) {
            lane[l] = lane[l].max(t);
        }
    }
    #[inline(always)]
    fn total<const N: usize>(lanes: &[[f64; LANES]; N]) -> [f64; N] {
        let mut sum = [0.0f64; N];
        for l in 0..LANES {
            for (total, lane) in sum.iter_mut().zip(lanes) {
                *total += lane[l];
            }
        }
        sum
    }
    let mut max = [0.0f64; X];
    for l in 0..LANES {
        for (total, lane) in max.iter_mut().zip(&maxima) {
            *total = total.max(lane[l]);
        }
    }
    (total(&sums_a), total(&sums_b), max)
}

/// The terms of one pair (or the sums of one row) in [`sum_row`]: two groups of summed values
/// and the maximised ones.
pub(crate) type Terms<const A: usize, const B: usize, const X: usize> =
    ([f64; A], [f64; B], [f64; X]);

/// One leaf's neighbour search state and candidate copies (per thread, candidate-sized).
#[derive(Default)]
struct LeafScratch {
    cache: NeighbourCache,
    ranges: Vec<TreeRange>,
    candidates: Columns,
    picks: Picks,
}

/// Runs `row(candidates, t, out_index, out)` for every particle t (tree order) of every leaf, on
/// the symmetric candidates of its leaf (far ones dropped with lanes kept) or, where the leaf
/// needs per-particle lists, on its own; leaves in parallel, `out` the leaf's part of `out`
/// (`out_index` = t − the leaf's first particle).
pub(crate) fn for_each_row<O, R>(tree: &Tree, a: &Columns, out: O, row: &R)
where
    O: LeafOutput,
    R: Fn(&Columns, usize, usize, &mut O) + Sync,
{
    tree.par_for_each_leaf(out, &|s: &mut LeafScratch, leaf, mut o: O| {
        let (start, end) = tree.leaf_range(leaf);
        let per_particle = tree.leaf_needs_particle_lists(leaf) || {
            tree.leaf_neighbours_cached(leaf, PairRule::Symmetric, &mut s.cache, &mut s.ranges);
            ranges_len(&s.ranges) > LEAF_LIST_LIMIT
        };
        if !per_particle {
            let (bounds, reach) = (tree.leaf_bounds(leaf), tree.leaf_reach(leaf));
            s.candidates
                .load_near(a, &s.ranges, tree, &bounds, reach, &mut s.picks);
        }
        for t in start as usize..end as usize {
            if per_particle {
                tree.particle_neighbours(t, PairRule::Symmetric, &mut s.ranges);
                let p = [a.col[X][t], a.col[Y][t], a.col[Z][t]];
                let point = Aabb { lo: p, hi: p };
                let reach = tree.support_radii()[t];
                s.candidates
                    .load_near(a, &s.ranges, tree, &point, reach, &mut s.picks);
            }
            row(&s.candidates, t, t - start as usize, &mut o);
        }
    });
}

/// The number of candidates the pair loop visits, summed over every particle of `tree` with the
/// support radii `support · smoothing_length` (the rows each particle's sum runs over: the kept
/// candidates of its leaf with their lane padding, or its own list). Divided by the neighbours
/// found it measures the wasted pair evaluations (`starsph bench density` prints it). Sets the
/// tree's smoothing lengths.
///
/// # Errors
/// [`Error::LengthMismatch`](crate::Error::LengthMismatch) or an invalid h, as
/// [`Tree::set_smoothing_lengths`].
pub fn candidates_visited(
    tree: &mut Tree,
    smoothing_length: &[f64],
    support: f64,
) -> crate::Result<u64> {
    tree.set_smoothing_lengths(smoothing_length, support)?;
    let tree = &*tree;
    let mut a = Columns::default();
    a.reset(tree, 3);
    let mut visited = vec![0u64; tree.len()];
    for_each_row(
        tree,
        &a,
        &mut visited[..],
        &|c, _, o, v: &mut &mut [u64]| {
            v[o] = c.len() as u64;
        },
    );
    Ok(visited.iter().sum())
}

/// The reusable buffers of the pair-loop passes: the tree-order input columns and the tree-order
/// outputs. A caller that passes the same workspace to every pass (the `_in` forms:
/// [`density_in`](crate::density::density_in), [`hydro::hydro_forces_in`](crate::hydro::hydro_forces_in),
/// …) makes no N-sized allocation in them once it has grown to the largest N; the forms without
/// `_in` use a fresh one. The contents between calls are of no use to the caller.
#[derive(Debug, Default)]
pub struct Workspace {
    /// Input columns in tree order.
    pub(crate) columns: Columns,
    /// A per-particle input read only on the i side (tree order), e.g. ρ_i of the gradients.
    pub(crate) own: Vec<f64>,
    /// Scalar outputs in tree order.
    pub(crate) sums: [Vec<f64>; 4],
    /// Count outputs in tree order.
    pub(crate) counts: Vec<u32>,
    /// Vector outputs in tree order.
    pub(crate) vectors: Vec<Vec3>,
}

impl Workspace {
    /// An empty workspace (it grows on first use).
    pub fn new() -> Self {
        Workspace::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn columns(n: usize) -> Columns {
        let mut c = Columns {
            width: 3,
            ..Default::default()
        };
        for q in 0..3 {
            c.col[q] = (0..n).map(|i| (i * 3 + q) as f64).collect();
        }
        c
    }

    #[test]
    fn sum_row_puts_candidate_o_in_lane_o_mod_lanes_and_combines_in_lane_order() {
        // Terms whose sum depends on the order of addition: each lane's sum is formed in order and
        // the lanes are added in lane order.
        for n in [0, 1, 7, 8, 9, 23, 64, 70] {
            let c = columns(n);
            let value = |x: f64| 1.0 / (1.0 + x) + 1e-17 * x;
            let (s, _, x) = sum_row::<3, 2, 0, 1>(&c, |j| ([value(j(X)), 1.0], [], [j(Z)]));
            let mut lanes = [0.0f64; LANES];
            for o in 0..n {
                lanes[o % LANES] += value((o * 3) as f64);
            }
            let mut expected = 0.0;
            for l in lanes {
                expected += l;
            }
            assert_eq!(s[0].to_bits(), expected.to_bits(), "n = {n}");
            assert_eq!(s[1] as usize, n);
            assert_eq!(x[0], if n == 0 { 0.0 } else { (3 * n - 1) as f64 });
        }
    }

    #[test]
    fn tree_order_gather_and_workspace_keep_capacity() {
        let p: Vec<Vec3> = (0..500)
            .map(|i| {
                let f = i as f64;
                [(f * 0.37).fract(), (f * 0.61).fract(), (f * 0.11).fract()]
            })
            .collect();
        let tree = Tree::build(&p).unwrap();
        let values: Vec<f64> = (0..p.len()).map(|i| i as f64).collect();
        let mut c = Columns::default();
        c.reset(&tree, 4);
        c.set(3, &tree, |i| values[i]);
        assert_eq!(c.column(3), &tree.to_tree_order(&values)[..]);
        assert_eq!(c.column(X), tree.coordinates().0);
        let ptr = c.column(3).as_ptr();
        c.reset(&tree, 4);
        c.set(3, &tree, |i| 2.0 * values[i]);
        assert_eq!(ptr, c.column(3).as_ptr(), "the column was reallocated");
        let mut v = vec![1u32; 10];
        let ptr = v.as_ptr();
        assert_eq!(&*zeroed(&mut v, 7), &[0u32; 7][..]);
        assert_eq!(ptr, v.as_ptr());
    }

    #[test]
    fn every_symmetric_neighbour_is_among_the_candidates_visited() {
        // Clustered points with h spread over a factor 4: each particle's rows must hold every j
        // with r_ij < 2 max(h_i, h_j), so the count visited is at least the brute-force count.
        let mut seed = 7u64;
        let mut next = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let n = 3000;
        let p: Vec<Vec3> = (0..n)
            .map(|k| {
                let s = if k % 3 == 0 { 0.2 } else { 1.0 };
                [s * next(), s * next(), s * next()]
            })
            .collect();
        let h: Vec<f64> = (0..n).map(|_| 0.03 + 0.09 * next()).collect();
        let mut tree = Tree::build(&p).unwrap();
        let visited = candidates_visited(&mut tree, &h, 2.0).unwrap();
        let mut pairs = 0u64;
        for i in 0..n {
            for j in 0..n {
                let s = 2.0 * h[i].max(h[j]);
                pairs += (crate::math::distance2(&p[i], &p[j]) < s * s) as u64;
            }
        }
        assert!(visited >= pairs, "{visited} candidates for {pairs} pairs");
        // And it is a real filter: far fewer than all N² pairs.
        assert!(visited < (n * n / 4) as u64, "{visited} of {} pairs", n * n);
    }
}
