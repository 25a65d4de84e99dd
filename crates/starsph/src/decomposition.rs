//! Domain decomposition of the global k-d tree into contiguous runs of subtrees, one run per rank
//! (process), with order-fixed global sums and the serial reference of each rank's halo.
//!
//! # The cut
//! The serial tree ([`Tree`]) splits by count at the median, numbers its nodes in heap order and
//! puts every leaf at the same depth; its particles are stored in tree order, so every node is a
//! contiguous tree-order range ([`Tree::node_range`]). Cutting the tree at depth `d` gives
//! `S = 2^d` subtrees (the nodes `2^d − 1 .. 2^{d+1} − 1`), which in subtree order tile the
//! tree order `0..N` without gaps. A [`Decomposition`] of `K` ranks picks the smallest `d` with
//! `S ≥ SUBTREES_PER_RANK · K` (capped by the tree's depth, so `S` never exceeds the number of
//! leaves), measures the cost of each subtree, and gives every rank a contiguous run of subtrees,
//! so a rank owns one contiguous tree-order range of particles. Many more pieces than processes,
//! assigned as contiguous runs balanced by measured work, is the domain decomposition of
//! GADGET-2 (Springel 2005, MNRAS 364, 1105, §5, there on segments of a Peano–Hilbert curve);
//! here the pieces are subtrees of the serial tree, so every particle sees the same neighbours,
//! tree cells and order of summation whatever the number of ranks.
//!
//! # Costs
//! Per-particle costs are given **in tree order** (`cost[t]` for tree index `t`; a cost array in
//! original order converts with [`Tree::to_tree_order`]), since the passes that measure them run
//! in tree order. They must be finite and ≥ 0, with a finite total; without costs each particle
//! costs 1. A subtree's cost is the sum of its particles' costs, added in tree order.
//!
//! # The partition
//! [`partition`] splits the subtree costs into `K` contiguous runs minimising the largest run
//! cost, exactly: it is the binary search on the answer with a greedy probe (Pınar & Aykanat
//! 2004, "Fast optimal load balancing algorithms for 1D partitioning", J. Parallel Distrib.
//! Comput. 64, 974). The probe for a bound `B` fills runs from the left while their cost stays
//! ≤ `B`; it succeeds when at most `K` runs are needed, which holds exactly for `B ≥ B*`, the
//! optimal bottleneck. The search runs over the bit patterns of the non-negative `f64` (ordered
//! as the integers), so after at most 64 probes of `O(S)` each it ends at the smallest `f64` for
//! which the probe succeeds, which is `B*` itself. Run costs are always added left to right from
//! the run's first subtree, the same additions in the probe, the final partition and
//! [`Decomposition::rank_costs`]; that sum only grows when a run is extended on either side, which
//! is what the greedy argument needs, so the result is exact in floating point too.
//!
//! # Sums independent of the rank count
//! A floating-point sum depends on the order of its additions (Higham 2002, *Accuracy and
//! Stability of Numerical Algorithms*, ch. 4). A global sum formed from one partial per rank
//! would change its bits with `K`. Here sums are formed from one partial per *sum subtree*, the
//! nodes at the [`sum_depth`] of the tree, which depends on the tree and [`MAX_RANKS`] only,
//! never on `K`: each partial is added in tree order within its sum subtree
//! ([`subtree_partial_sums`], or per rank from its own values, [`rank_partial_sums`]) and the
//! partials are added in subtree order ([`combine`]). Because `K ≤ MAX_RANKS`, the cut depth is
//! never below the sum depth, so every sum subtree lies inside one rank's range, and the partials
//! of all ranks, concatenated in rank order, are the same numbers for every `K`: the combined
//! total is bit-identical for any rank count. The price is gathering at most
//! `SUBTREES_PER_RANK · MAX_RANKS` partials instead of `K`.
//!
//! # Halo
//! [`halo`] is the serial reference of what a rank must receive: the tree indices of other ranks'
//! particles `j` with `r_ij < support · max(h_i, h_j)` for some own particle `i` (the pairs with a
//! non-zero symmetrised kernel), found with the tree's symmetric per-leaf lists
//! ([`Tree::leaf_neighbours`] with [`PairRule::Symmetric`]) and tested pair by pair with the
//! tree's support radii, so the set is exact. [`halo_counts`] reports own and halo counts per
//! rank.
//!
//! Dependencies: [`error`](crate::error), [`math`](crate::math), [`tree`](crate::tree).

use std::ops::Range;

use crate::error::{Error, Result};
use crate::math::distance2;
use crate::tree::{PairRule, Tree, TreeRange};

/// Subtrees per rank the cut aims at: the cut depth is the smallest `d` with
/// `2^d ≥ SUBTREES_PER_RANK · K` (as the tree's depth allows). More subtrees balance better (a
/// rank's cost can be off the mean by at most one subtree's cost) and cost more bookkeeping.
pub const SUBTREES_PER_RANK: usize = 8;

/// The largest number of ranks a [`Decomposition`] supports. It fixes the granularity of the
/// order-fixed sums ([`sum_depth`]): `SUBTREES_PER_RANK · MAX_RANKS` sum subtrees at most, so
/// that the cut for any supported rank count is at least as fine.
pub const MAX_RANKS: usize = 4096;

/// `⌈log₂ n⌉` for `n ≥ 1`.
fn ceil_log2(n: usize) -> u32 {
    n.next_power_of_two().trailing_zeros()
}

/// Depth of the sum subtrees of `tree`: `log₂(SUBTREES_PER_RANK · MAX_RANKS)`, or the tree's
/// depth if that is smaller. Depends on the tree alone, not on the number of ranks.
pub fn sum_depth(tree: &Tree) -> u32 {
    ceil_log2(SUBTREES_PER_RANK * MAX_RANKS).min(tree.depth())
}

/// Depth at which a decomposition of `tree` into `ranks` ranks is cut: the smallest `d` with
/// `2^d ≥ SUBTREES_PER_RANK · ranks`, or the tree's depth if that is smaller.
pub fn cut_depth(tree: &Tree, ranks: usize) -> u32 {
    ceil_log2(SUBTREES_PER_RANK * ranks.max(1)).min(tree.depth())
}

/// First tree index of each node at depth `depth` (in node order), then `N`.
fn node_starts(tree: &Tree, depth: u32) -> Vec<u32> {
    let count = 1usize << depth;
    let mut starts: Vec<u32> = (0..count)
        .map(|s| tree.node_range(count - 1 + s).0)
        .collect();
    starts.push(tree.len() as u32);
    starts
}

/// The cost of a run: its costs added left to right.
fn run_cost(costs: &[f64]) -> f64 {
    costs.iter().fold(0.0, |a, &c| a + c)
}

/// Checks that every cost is finite and ≥ 0 (`what` says how the index is named in the error) and
/// that they add up to a finite total.
fn check_costs(costs: &[f64], what: &str) -> Result<()> {
    if let Some((i, &c)) = costs
        .iter()
        .enumerate()
        .find(|&(_, &c)| !(c.is_finite() && c >= 0.0))
    {
        return Err(Error::InvalidParameter {
            name: "cost".into(),
            message: format!("{what} {i}: {c} is not a finite number ≥ 0"),
        });
    }
    if !run_cost(costs).is_finite() {
        return Err(Error::InvalidParameter {
            name: "cost".into(),
            message: "the costs add up to more than the largest floating-point number".into(),
        });
    }
    Ok(())
}

/// Whether `costs` splits into at most `parts` contiguous runs each costing at most `bound`
/// (greedy: runs are filled from the left while their cost stays ≤ `bound`). Needs
/// `bound ≥` every single cost.
fn fits(costs: &[f64], parts: usize, bound: f64) -> bool {
    let mut runs = 1usize;
    let mut acc = 0.0f64;
    for &c in costs {
        let next = acc + c;
        if next <= bound {
            acc = next;
        } else {
            runs += 1;
            if runs > parts {
                return false;
            }
            acc = 0.0 + c;
        }
    }
    true
}

/// Splits `costs` (≥ 0, finite, with a finite total) into `parts` contiguous runs minimising the
/// largest run cost, a run's cost being its costs added left to right. Returns the `parts + 1`
/// boundaries `b` (`b[0] = 0`, `b[parts] = costs.len()`, non-decreasing): run `r` is
/// `b[r]..b[r + 1]`.
///
/// Exact (module docs: binary search on the answer over the `f64` bit patterns with a greedy
/// probe, at most 64 linear probes) and deterministic. Among the optimal partitions it returns the
/// greedy one at the optimal bound, except that no run is left empty while there are at least as
/// many costs as parts: when as many costs remain as runs, each remaining run takes one. With fewer
/// costs than parts, run `r < costs.len()` is the single cost `r` and the later runs are empty.
///
/// # Errors
/// [`Error::InvalidParameter`] naming `ranks` for `parts = 0`, and `cost` for a cost that is
/// negative or not finite (the message gives its index) or costs whose total is not finite.
pub fn partition(costs: &[f64], parts: usize) -> Result<Vec<usize>> {
    if parts == 0 {
        return Err(Error::InvalidParameter {
            name: "ranks".into(),
            message: "must be at least 1".into(),
        });
    }
    check_costs(costs, "subtree")?;
    let s = costs.len();
    if s <= parts {
        return Ok((0..=parts).map(|r| r.min(s)).collect());
    }
    // The optimal bottleneck lies in [largest cost, total]; the total always fits (one run).
    let lo = costs.iter().fold(0.0f64, |a, &c| a.max(c));
    let hi = run_cost(costs);
    let bound = if fits(costs, parts, lo) {
        lo
    } else {
        // Non-negative f64 are ordered as their bit patterns: bisect on those. Invariant: `lo`
        // does not fit, `hi` fits.
        let (mut lo_bits, mut hi_bits) = (lo.to_bits(), hi.to_bits());
        while hi_bits - lo_bits > 1 {
            let mid = lo_bits + (hi_bits - lo_bits) / 2;
            if fits(costs, parts, f64::from_bits(mid)) {
                hi_bits = mid;
            } else {
                lo_bits = mid;
            }
        }
        f64::from_bits(hi_bits)
    };
    let mut bounds = Vec::with_capacity(parts + 1);
    bounds.push(0);
    let mut start = 0usize;
    for r in 0..parts - 1 {
        // Leave at least one cost to each later run.
        let cap = s - (parts - 1 - r);
        let mut end = start + 1;
        let mut acc = 0.0 + costs[start];
        while end < cap && acc + costs[end] <= bound {
            acc += costs[end];
            end += 1;
        }
        bounds.push(end);
        start = end;
    }
    bounds.push(s);
    Ok(bounds)
}

/// A tree cut into `S = 2^d` subtrees, with a contiguous run of subtrees (and so a contiguous
/// tree-order range of particles) for each of `K` ranks, balanced by cost (module docs).
///
/// A decomposition belongs to the tree it was built from: the functions that take both check that
/// the particle count and depth agree.
#[derive(Clone, Debug)]
pub struct Decomposition {
    particles: usize,
    tree_depth: u32,
    cut_depth: u32,
    sum_depth: u32,
    /// First tree index of each subtree, then `N`.
    subtree_start: Vec<u32>,
    /// Cost of each subtree (its particles' costs added in tree order).
    subtree_cost: Vec<f64>,
    /// First subtree of each rank, then `S`.
    rank_start: Vec<usize>,
    /// Cost of each rank (its subtrees' costs added in subtree order).
    rank_cost: Vec<f64>,
    /// Total cost (the subtree costs added in subtree order).
    total_cost: f64,
    /// First tree index of each sum subtree, then `N`.
    sum_start: Vec<u32>,
}

impl Decomposition {
    /// A decomposition of `tree` into `ranks` ranks, every particle costing 1 (the ranks then
    /// balance particle counts).
    ///
    /// # Errors
    /// As [`Decomposition::with_costs`] (`ranks`).
    pub fn new(tree: &Tree, ranks: usize) -> Result<Decomposition> {
        Decomposition::build(tree, ranks, None)
    }

    /// A decomposition of `tree` into `ranks` ranks, balanced by the per-particle costs `cost` (in
    /// tree order, finite and ≥ 0). The cut depth is [`cut_depth`]; the runs are the optimal
    /// [`partition`] of the subtree costs. If the tree has fewer leaves than `ranks`, the ranks
    /// after the last subtree own nothing.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `ranks` for `ranks = 0`, more ranks than particles or
    /// more than [`MAX_RANKS`]; naming `cost` for a cost that is negative or not finite (the
    /// message gives its tree index) or costs whose total is not finite;
    /// [`Error::LengthMismatch`] (`cost`) for a cost array of another length than the tree.
    pub fn with_costs(tree: &Tree, ranks: usize, cost: &[f64]) -> Result<Decomposition> {
        Decomposition::build(tree, ranks, Some(cost))
    }

    fn build(tree: &Tree, ranks: usize, cost: Option<&[f64]>) -> Result<Decomposition> {
        let n = tree.len();
        if ranks == 0 {
            return Err(Error::InvalidParameter {
                name: "ranks".into(),
                message: "must be at least 1".into(),
            });
        }
        if ranks > n {
            return Err(Error::InvalidParameter {
                name: "ranks".into(),
                message: format!("{ranks} ranks for {n} particles: at most one rank per particle"),
            });
        }
        if ranks > MAX_RANKS {
            return Err(Error::InvalidParameter {
                name: "ranks".into(),
                message: format!("{ranks} exceeds the largest supported count {MAX_RANKS}"),
            });
        }
        let cut = cut_depth(tree, ranks);
        let subtree_start = node_starts(tree, cut);
        let mut d = Decomposition {
            particles: n,
            tree_depth: tree.depth(),
            cut_depth: cut,
            sum_depth: sum_depth(tree),
            subtree_cost: vec![0.0; subtree_start.len() - 1],
            subtree_start,
            rank_start: Vec::new(),
            rank_cost: Vec::new(),
            total_cost: 0.0,
            sum_start: node_starts(tree, sum_depth(tree)),
        };
        d.measure(cost)?;
        d.rank_start = partition(&d.subtree_cost, ranks)?;
        d.rank_cost = d.run_costs();
        Ok(d)
    }

    /// Sets the subtree costs and total from per-particle costs (tree order), or from counts.
    fn measure(&mut self, cost: Option<&[f64]>) -> Result<()> {
        let mut subtree_cost = Vec::with_capacity(self.subtree_count());
        match cost {
            None => {
                // Adding n ones gives n exactly (n < 2⁵³).
                for w in self.subtree_start.windows(2) {
                    subtree_cost.push(f64::from(w[1] - w[0]));
                }
            }
            Some(cost) => {
                if cost.len() != self.particles {
                    return Err(Error::LengthMismatch {
                        what: "cost",
                        found: cost.len(),
                        expected: self.particles,
                    });
                }
                check_costs(cost, "tree index")?;
                for w in self.subtree_start.windows(2) {
                    subtree_cost.push(run_cost(&cost[w[0] as usize..w[1] as usize]));
                }
            }
        }
        // Each subtree cost is at most the sum of all costs added in tree order, which is finite.
        self.total_cost = run_cost(&subtree_cost);
        self.subtree_cost = subtree_cost;
        Ok(())
    }

    /// The cost of every rank's run, added in subtree order.
    fn run_costs(&self) -> Vec<f64> {
        self.rank_start
            .windows(2)
            .map(|w| run_cost(&self.subtree_cost[w[0]..w[1]]))
            .collect()
    }

    /// Replaces the costs with newly measured per-particle costs (tree order), keeping the
    /// partition: [`imbalance`](Self::imbalance) and [`needs_recut`](Self::needs_recut) then tell
    /// how well the current runs fit the new costs.
    ///
    /// # Errors
    /// As [`Decomposition::with_costs`] (`cost`); on error the decomposition is unchanged.
    pub fn set_costs(&mut self, tree: &Tree, cost: &[f64]) -> Result<()> {
        self.check_tree(tree)?;
        let mut d = self.clone();
        d.measure(Some(cost))?;
        d.rank_cost = d.run_costs();
        *self = d;
        Ok(())
    }

    /// Checks that `tree` is the tree this decomposition was built for (same particle count and
    /// depth).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `decomposition` otherwise.
    pub fn check_tree(&self, tree: &Tree) -> Result<()> {
        if tree.len() != self.particles || tree.depth() != self.tree_depth {
            return Err(Error::InvalidParameter {
                name: "decomposition".into(),
                message: format!(
                    "built for a tree of {} particles and depth {}, used with one of {} and depth {}",
                    self.particles,
                    self.tree_depth,
                    tree.len(),
                    tree.depth()
                ),
            });
        }
        Ok(())
    }

    fn check_rank(&self, rank: usize) -> Result<()> {
        if rank >= self.ranks() {
            return Err(Error::InvalidParameter {
                name: "rank".into(),
                message: format!("{rank} is not below the rank count {}", self.ranks()),
            });
        }
        Ok(())
    }

    /// Number of particles of the tree.
    pub fn len(&self) -> usize {
        self.particles
    }

    /// Always false: a tree holds at least one particle.
    pub fn is_empty(&self) -> bool {
        self.particles == 0
    }

    /// Number of ranks `K`.
    pub fn ranks(&self) -> usize {
        self.rank_start.len() - 1
    }

    /// Depth at which the tree is cut into subtrees.
    pub fn cut_depth(&self) -> u32 {
        self.cut_depth
    }

    /// Number of subtrees `S = 2^cut_depth`.
    pub fn subtree_count(&self) -> usize {
        self.subtree_start.len() - 1
    }

    /// Particles of subtree `s` (node `2^d − 1 + s`), as a tree-order range; `None` for
    /// `s ≥ S`.
    pub fn subtree_range(&self, s: usize) -> Option<TreeRange> {
        (s < self.subtree_count()).then(|| (self.subtree_start[s], self.subtree_start[s + 1]))
    }

    /// Cost of every subtree, in subtree order.
    pub fn subtree_costs(&self) -> &[f64] {
        &self.subtree_cost
    }

    /// Cost of every rank, in rank order.
    pub fn rank_costs(&self) -> &[f64] {
        &self.rank_cost
    }

    /// The subtrees of `rank`, a run of consecutive subtree numbers (empty for a rank that owns
    /// nothing).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `rank` for `rank ≥ K`.
    pub fn rank_subtrees(&self, rank: usize) -> Result<Range<usize>> {
        self.check_rank(rank)?;
        Ok(self.rank_start[rank]..self.rank_start[rank + 1])
    }

    /// The particles of `rank`, as a tree-order range: ranks follow one another in tree order and
    /// together cover `0..N`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `rank` for `rank ≥ K`.
    pub fn rank_range(&self, rank: usize) -> Result<TreeRange> {
        let s = self.rank_subtrees(rank)?;
        Ok((self.subtree_start[s.start], self.subtree_start[s.end]))
    }

    /// The rank owning tree index `t`; `None` for `t ≥ N`.
    pub fn owner(&self, t: usize) -> Option<usize> {
        if t >= self.particles {
            return None;
        }
        // The last rank whose first particle is at or before t (ranks owning nothing share their
        // start with the next rank, so they are never the last such).
        let k = self.ranks();
        Some(self.rank_start[..k].partition_point(|&s| self.subtree_start[s] as usize <= t) - 1)
    }

    /// Largest rank cost over the mean rank cost (≥ 1; 1 when every cost is 0).
    pub fn imbalance(&self) -> f64 {
        if self.total_cost == 0.0 {
            return 1.0;
        }
        let max = self.rank_cost.iter().fold(0.0f64, |a, &c| a.max(c));
        max / (self.total_cost / self.ranks() as f64)
    }

    /// Whether the imbalance exceeds `threshold` (e.g. 1.1), so that a new decomposition should be
    /// made from the costs last set.
    pub fn needs_recut(&self, threshold: f64) -> bool {
        self.imbalance() > threshold
    }

    /// Depth of the sum subtrees ([`sum_depth`] of the tree).
    pub fn sum_depth(&self) -> u32 {
        self.sum_depth
    }

    /// Number of sum subtrees, `2^sum_depth`; the same for every rank count.
    pub fn sum_subtree_count(&self) -> usize {
        self.sum_start.len() - 1
    }

    /// The sum subtrees inside the range of `rank` (consecutive; every sum subtree lies inside
    /// one rank's range).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `rank` for `rank ≥ K`.
    pub fn rank_sum_subtrees(&self, rank: usize) -> Result<Range<usize>> {
        let s = self.rank_subtrees(rank)?;
        // The cut is never finer than the sum subtrees: subtree s is sum subtrees
        // s·2^(sum − cut) .. (s + 1)·2^(sum − cut).
        let shift = self.sum_depth - self.cut_depth;
        Ok(s.start << shift..s.end << shift)
    }
}

/// One partial sum per sum subtree of `decomposition` ([`Decomposition::sum_subtree_count`] of
/// them, in subtree order), each adding `values` (tree order, one per particle) in tree order
/// within its sum subtree. [`combine`] adds them into a total that does not depend on the number
/// of ranks.
///
/// # Errors
/// [`Error::LengthMismatch`] (`values`) for an array of another length than the tree.
pub fn subtree_partial_sums(values: &[f64], decomposition: &Decomposition) -> Result<Vec<f64>> {
    if values.len() != decomposition.len() {
        return Err(Error::LengthMismatch {
            what: "values",
            found: values.len(),
            expected: decomposition.len(),
        });
    }
    Ok(decomposition
        .sum_start
        .windows(2)
        .map(|w| run_cost(&values[w[0] as usize..w[1] as usize]))
        .collect())
}

/// The partial sums of the sum subtrees of `rank` ([`Decomposition::rank_sum_subtrees`]), from
/// that rank's values alone: `own_values` holds one value per particle of the rank's range, in
/// tree order. The same numbers as the rank's part of [`subtree_partial_sums`], so the partials
/// of all ranks, concatenated in rank order, are the same for every rank count.
///
/// # Errors
/// [`Error::InvalidParameter`] naming `rank` for `rank ≥ K`; [`Error::LengthMismatch`]
/// (`values`) for an array of another length than the rank's range.
pub fn rank_partial_sums(
    own_values: &[f64],
    decomposition: &Decomposition,
    rank: usize,
) -> Result<Vec<f64>> {
    let (a, b) = decomposition.rank_range(rank)?;
    if own_values.len() != (b - a) as usize {
        return Err(Error::LengthMismatch {
            what: "values",
            found: own_values.len(),
            expected: (b - a) as usize,
        });
    }
    let sums = decomposition.rank_sum_subtrees(rank)?;
    Ok(decomposition.sum_start[sums.start..=sums.end]
        .windows(2)
        .map(|w| run_cost(&own_values[(w[0] - a) as usize..(w[1] - a) as usize]))
        .collect())
}

/// The partial sums added in subtree order (left to right).
pub fn combine(partials: &[f64]) -> f64 {
    run_cost(partials)
}

/// The tree indices, sorted, of the particles of other ranks that a rank must receive: every `j`
/// outside the range of `rank` with `r_ij < support · max(h_i, h_j)` for some particle `i` of
/// the rank (the symmetric rule of [`PairRule::Symmetric`], with the support radii
/// `support · h` last set by [`Tree::set_smoothing_lengths`]; before that they are 0 and the halo
/// is empty). Exact: candidates come from the per-leaf symmetric lists of the rank's leaves and
/// each is tested against the leaf's particles with the same comparison as
/// [`Tree::symmetric_neighbours`].
///
/// # Errors
/// [`Error::InvalidParameter`] naming `decomposition` if it was built for another tree, `rank`
/// for `rank ≥ K`.
pub fn halo(tree: &Tree, decomposition: &Decomposition, rank: usize) -> Result<Vec<u32>> {
    decomposition.check_tree(tree)?;
    let (a, b) = decomposition.rank_range(rank)?;
    let subtrees = decomposition.rank_subtrees(rank)?;
    let shift = tree.depth() - decomposition.cut_depth();
    let (x, y, z) = tree.coordinates();
    let sr = tree.support_radii();
    let mut wanted = vec![false; tree.len()];
    let mut ranges = Vec::new();
    for leaf in subtrees.start << shift..subtrees.end << shift {
        tree.leaf_neighbours(leaf, PairRule::Symmetric, &mut ranges);
        let (s, e) = tree.leaf_range(leaf);
        for &(c0, c1) in &ranges {
            // The candidates outside the rank's own range a..b.
            for (p0, p1) in [(c0, c1.min(a)), (c0.max(b), c1)] {
                for j in p0 as usize..p1 as usize {
                    if wanted[j] {
                        continue;
                    }
                    let pj = [x[j], y[j], z[j]];
                    wanted[j] = (s as usize..e as usize).any(|i| {
                        let r = sr[i].max(sr[j]);
                        distance2(&[x[i], y[i], z[i]], &pj) < r * r
                    });
                }
            }
        }
    }
    Ok(wanted
        .iter()
        .enumerate()
        .filter(|&(_, &w)| w)
        .map(|(j, _)| j as u32)
        .collect())
}

/// The particles a rank holds: its own and its halo ([`halo`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RankLoad {
    /// Particles owned by the rank.
    pub own: usize,
    /// Particles of other ranks it must receive.
    pub halo: usize,
}

/// Own and halo counts of every rank, in rank order.
///
/// # Errors
/// As [`halo`] (`decomposition`).
pub fn halo_counts(tree: &Tree, decomposition: &Decomposition) -> Result<Vec<RankLoad>> {
    (0..decomposition.ranks())
        .map(|r| {
            let (a, b) = decomposition.rank_range(r)?;
            Ok(RankLoad {
                own: (b - a) as usize,
                halo: halo(tree, decomposition, r)?.len(),
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::{Aabb, Vec3};
    use crate::setup::random::{uniform_random, Xoshiro256PlusPlus};

    fn unit_box() -> Aabb {
        Aabb {
            lo: [0.0; 3],
            hi: [1.0; 3],
        }
    }

    fn points(n: usize, seed: u64) -> Vec<Vec3> {
        uniform_random(n, unit_box(), 1.0, seed).unwrap().position
    }

    /// Checks the shape of `d` against `tree`: ranks in order cover 0..N contiguously, every
    /// particle is owned by exactly the rank whose range holds it, rank costs add the subtree costs.
    fn check_cover(tree: &Tree, d: &Decomposition) {
        let n = tree.len();
        let mut count = vec![0u32; n];
        let mut next = 0u32;
        let mut next_subtree = 0usize;
        for r in 0..d.ranks() {
            let s = d.rank_subtrees(r).unwrap();
            assert_eq!(s.start, next_subtree, "rank {r} subtrees follow on");
            next_subtree = s.end;
            let (a, b) = d.rank_range(r).unwrap();
            assert_eq!(
                a,
                next,
                "rank {r} starts where rank {} ends",
                r.wrapping_sub(1)
            );
            assert!(b >= a);
            next = b;
            for t in a..b {
                count[t as usize] += 1;
                assert_eq!(d.owner(t as usize), Some(r));
            }
            let want = run_cost(&d.subtree_costs()[s]);
            assert_eq!(d.rank_costs()[r].to_bits(), want.to_bits());
        }
        assert_eq!(next as usize, n);
        assert_eq!(next_subtree, d.subtree_count());
        assert!(count.iter().all(|&c| c == 1), "every particle in one rank");
        assert_eq!(d.owner(n), None);
        assert!(d.rank_subtrees(d.ranks()).is_err());
        // Subtrees are the nodes at the cut depth.
        let first = (1usize << d.cut_depth()) - 1;
        for s in 0..d.subtree_count() {
            assert_eq!(d.subtree_range(s), Some(tree.node_range(first + s)));
        }
        assert_eq!(d.subtree_range(d.subtree_count()), None);
    }

    #[test]
    fn unit_costs_cover_every_particle_once_within_the_subtree_bound() {
        for (n, seed) in [(1000, 1), (5003, 2), (20_000, 3)] {
            let tree = Tree::build(&points(n, seed)).unwrap();
            for k in [1, 2, 3, 4, 5, 7, 8, 9, 16] {
                let d = Decomposition::new(&tree, k).unwrap();
                check_cover(&tree, &d);
                assert!(
                    d.subtree_count() >= 8 * k || d.cut_depth() == tree.depth(),
                    "n {n}, k {k}: {} subtrees",
                    d.subtree_count()
                );
                assert!(d.subtree_count() < 16 * k || d.cut_depth() == 0);
                // Optimal runs are within one subtree of the mean: imbalance ≤ 1 + largest
                // subtree / (N/K).
                let largest = d.subtree_costs().iter().fold(0.0f64, |a, &c| a.max(c));
                let bound = 1.0 + largest / (n as f64 / k as f64);
                assert!(
                    d.imbalance() <= bound,
                    "n {n}, k {k}: imbalance {} > {bound}",
                    d.imbalance()
                );
                assert!(d.imbalance() >= 1.0);
                // Unit costs are particle counts.
                for r in 0..k {
                    let (a, b) = d.rank_range(r).unwrap();
                    assert_eq!(d.rank_costs()[r], f64::from(b - a));
                }
            }
        }
    }

    #[test]
    fn more_ranks_than_leaves_leaves_the_last_ranks_empty() {
        // 50 particles in 8 leaves of ≤ 12: 20 ranks get the 8 subtrees, one each, then nothing.
        let tree = Tree::build(&points(50, 4)).unwrap();
        assert_eq!(tree.leaf_count(), 8);
        let d = Decomposition::new(&tree, 20).unwrap();
        check_cover(&tree, &d);
        assert_eq!(d.subtree_count(), 8);
        for r in 0..20 {
            let (a, b) = d.rank_range(r).unwrap();
            assert_eq!(b > a, r < 8, "rank {r}");
        }
    }

    /// Cost 100 for the particles in the corner x, y, z < 0.1, 1 elsewhere (tree order).
    fn corner_costs(tree: &Tree) -> Vec<f64> {
        let (x, y, z) = tree.coordinates();
        (0..tree.len())
            .map(|t| {
                if x[t] < 0.1 && y[t] < 0.1 && z[t] < 0.1 {
                    100.0
                } else {
                    1.0
                }
            })
            .collect()
    }

    #[test]
    fn skewed_costs_are_balanced_better_than_counts() {
        let tree = Tree::build(&points(20_000, 5)).unwrap();
        let cost = corner_costs(&tree);
        for k in [2, 3, 4, 6] {
            let by_count = Decomposition::new(&tree, k).unwrap();
            let mut measured = by_count.clone();
            measured.set_costs(&tree, &cost).unwrap();
            // The partition is kept; only the costs changed.
            for r in 0..k {
                assert_eq!(
                    measured.rank_range(r).unwrap(),
                    by_count.rank_range(r).unwrap()
                );
            }
            let by_cost = Decomposition::with_costs(&tree, k, &cost).unwrap();
            check_cover(&tree, &by_cost);
            let (old, new) = (measured.imbalance(), by_cost.imbalance());
            assert!(new < old, "k {k}: by cost {new}, by count {old}");
            assert!(measured.needs_recut(1.1), "k {k}: by count {old}");
            assert!(!by_cost.needs_recut(1.1), "k {k}: by cost {new}");
            let largest = by_cost
                .subtree_costs()
                .iter()
                .fold(0.0f64, |a, &c| a.max(c));
            let total: f64 = cost.iter().sum();
            assert!(new <= 1.0 + largest / (total / k as f64));
            // The optimum: no partition of the same subtrees does better (it is exact, see
            // `partition_is_optimal`), and counts do worse.
            assert!(
                by_cost.rank_costs().iter().fold(0.0f64, |a, &c| a.max(c))
                    <= measured.rank_costs().iter().fold(0.0f64, |a, &c| a.max(c))
            );
        }
    }

    /// The smallest largest-run cost over all ways to cut `costs` into `parts` runs (empty runs
    /// allowed), by enumeration.
    fn brute_bottleneck(costs: &[f64], parts: usize) -> f64 {
        if parts == 1 {
            return run_cost(costs);
        }
        (0..=costs.len())
            .map(|e| run_cost(&costs[..e]).max(brute_bottleneck(&costs[e..], parts - 1)))
            .fold(f64::INFINITY, f64::min)
    }

    #[test]
    fn partition_is_optimal() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(11);
        for case in 0..600 {
            let s = 1 + case % 10;
            let parts = 1 + (case / 10) % 5;
            let costs: Vec<f64> = (0..s)
                .map(|_| match case % 3 {
                    // Small integers: ties and zeros.
                    0 => (rng.uniform_f64() * 4.0).floor(),
                    // Mixed magnitudes.
                    1 => rng.uniform_f64() * 10f64.powf(6.0 * rng.uniform_f64() - 3.0),
                    _ => rng.uniform_f64(),
                })
                .collect();
            let b = partition(&costs, parts).unwrap();
            assert_eq!(b.len(), parts + 1);
            assert_eq!((b[0], b[parts]), (0, s));
            assert!(b.windows(2).all(|w| w[0] <= w[1]));
            if s >= parts {
                assert!(b.windows(2).all(|w| w[0] < w[1]), "no empty run: {b:?}");
            }
            let got = b
                .windows(2)
                .map(|w| run_cost(&costs[w[0]..w[1]]))
                .fold(0.0f64, f64::max);
            let want = brute_bottleneck(&costs, parts);
            assert_eq!(got.to_bits(), want.to_bits(), "{costs:?} in {parts}: {b:?}");
        }
        assert_eq!(partition(&[], 3).unwrap(), vec![0, 0, 0, 0]);
        assert_eq!(partition(&[0.0; 5], 2).unwrap(), vec![0, 4, 5]);
    }

    fn invalid(e: Error) -> (String, String) {
        match e {
            Error::InvalidParameter { name, message } => (name, message),
            other => panic!("not InvalidParameter: {other}"),
        }
    }

    #[test]
    fn bad_ranks_and_costs_are_errors() {
        let tree = Tree::build(&points(5000, 6)).unwrap();
        for k in [0, 5001, MAX_RANKS + 1] {
            let (name, message) = invalid(Decomposition::new(&tree, k).unwrap_err());
            assert_eq!(name, "ranks", "k {k}: {message}");
        }
        assert_eq!(invalid(partition(&[1.0], 0).unwrap_err()).0, "ranks");
        for bad in [-1.0, f64::NAN, f64::INFINITY] {
            let mut cost = vec![1.0; 5000];
            cost[1234] = bad;
            let (name, message) = invalid(Decomposition::with_costs(&tree, 3, &cost).unwrap_err());
            assert_eq!(name, "cost");
            assert!(message.contains("tree index 1234"), "{message}");
            let (name, message) = invalid(partition(&cost[1000..1300], 2).unwrap_err());
            assert_eq!(name, "cost");
            assert!(message.contains("subtree 234"), "{message}");
        }
        let (name, _) =
            invalid(Decomposition::with_costs(&tree, 3, &vec![1e305; 5000]).unwrap_err());
        assert_eq!(name, "cost");
        assert!(matches!(
            Decomposition::with_costs(&tree, 3, &[1.0; 10]),
            Err(Error::LengthMismatch {
                what: "cost",
                found: 10,
                expected: 5000
            })
        ));
        // A failed set_costs leaves the decomposition as it was; another tree is refused.
        let mut d = Decomposition::new(&tree, 3).unwrap();
        let before = d.rank_costs().to_vec();
        assert!(d.set_costs(&tree, &[-1.0; 5000]).is_err());
        assert_eq!(d.rank_costs(), &before[..]);
        let other = Tree::build(&points(4000, 6)).unwrap();
        assert_eq!(
            invalid(d.set_costs(&other, &[1.0; 4000]).unwrap_err()).0,
            "decomposition"
        );
        assert_eq!(invalid(halo(&other, &d, 0).unwrap_err()).0, "decomposition");
        assert_eq!(invalid(halo(&tree, &d, 3).unwrap_err()).0, "rank");
        assert_eq!(
            invalid(rank_partial_sums(&[], &d, 3).unwrap_err()).0,
            "rank"
        );
        assert!(matches!(
            subtree_partial_sums(&[1.0; 3], &d),
            Err(Error::LengthMismatch { what: "values", .. })
        ));
        assert!(matches!(
            rank_partial_sums(&[1.0; 3], &d, 0),
            Err(Error::LengthMismatch { what: "values", .. })
        ));
    }

    /// Values of mixed sign and magnitude (10⁻⁸ to 10⁸).
    fn mixed_values(n: usize, seed: u64) -> Vec<f64> {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        (0..n)
            .map(|_| {
                let sign = if rng.uniform_f64() < 0.5 { -1.0 } else { 1.0 };
                sign * rng.uniform_f64() * 10f64.powf(16.0 * rng.uniform_f64() - 8.0)
            })
            .collect()
    }

    #[test]
    fn combined_sums_are_bit_identical_for_any_rank_count() {
        // A tree of default leaves (sum subtrees = leaves) and one of single-particle leaves
        // deeper than the sum depth.
        for (n, leaf, ranks) in [(10_000, 12, 1..=7), (40_000, 1, 1..=3)] {
            let tree = Tree::build_with_leaf_size(&points(n, 7), leaf).unwrap();
            let values = mixed_values(n, 8);
            let d1 = Decomposition::new(&tree, 1).unwrap();
            assert_eq!(d1.sum_depth(), sum_depth(&tree));
            assert_eq!(
                d1.sum_depth(),
                tree.depth().min(ceil_log2(SUBTREES_PER_RANK * MAX_RANKS))
            );
            let reference = subtree_partial_sums(&values, &d1).unwrap();
            assert_eq!(reference.len(), d1.sum_subtree_count());
            let total = combine(&reference);
            let mut per_rank_totals = Vec::new();
            for k in ranks {
                // Random costs: the runs differ from those of counts.
                let cost: Vec<f64> = mixed_values(n, k as u64).iter().map(|v| v.abs()).collect();
                let d = Decomposition::with_costs(&tree, k, &cost).unwrap();
                assert_eq!(d.sum_subtree_count(), d1.sum_subtree_count());
                let mut partials = Vec::new();
                let mut naive = 0.0;
                for r in 0..k {
                    let (a, b) = d.rank_range(r).unwrap();
                    let own = &values[a as usize..b as usize];
                    let mine = rank_partial_sums(own, &d, r).unwrap();
                    assert_eq!(mine.len(), d.rank_sum_subtrees(r).unwrap().len());
                    partials.extend(mine);
                    naive += run_cost(own);
                }
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&partials), bits(&reference), "n {n}, k {k}");
                assert_eq!(
                    combine(&partials).to_bits(),
                    total.to_bits(),
                    "n {n}, k {k}"
                );
                per_rank_totals.push(naive);
            }
            if n == 10_000 {
                // One partial per rank would not do: its bits change with the rank count.
                assert!(
                    per_rank_totals
                        .iter()
                        .any(|t| t.to_bits() != per_rank_totals[0].to_bits()),
                    "{per_rank_totals:?}"
                );
            }
        }
    }

    /// Every tree index j not owned by `rank` with r_ij < 2 max(h_i, h_j) for an owned i, by
    /// testing all pairs in original order.
    fn brute_halo(tree: &Tree, d: &Decomposition, p: &[Vec3], h: &[f64], rank: usize) -> Vec<u32> {
        let owner = |i: usize| d.owner(tree.rank()[i] as usize).unwrap();
        let mut out: Vec<u32> = (0..p.len())
            .filter(|&j| owner(j) != rank)
            .filter(|&j| {
                (0..p.len()).any(|i| {
                    owner(i) == rank && distance2(&p[i], &p[j]) < (2.0 * h[i].max(h[j])).powi(2)
                })
            })
            .map(|j| tree.rank()[j])
            .collect();
        out.sort_unstable();
        out
    }

    #[test]
    fn halo_is_the_brute_force_set() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(9);
        let n = 400;
        let p = points(n, 10);
        // h over a decade, with a few large ones reaching across the box.
        let h: Vec<f64> = (0..n)
            .map(|i| {
                if i % 50 == 0 {
                    0.3
                } else {
                    0.01 + 0.09 * rng.uniform_f64()
                }
            })
            .collect();
        for leaf in [12, 4] {
            let mut tree = Tree::build_with_leaf_size(&p, leaf).unwrap();
            tree.set_smoothing_lengths(&h, 2.0).unwrap();
            for k in [2, 3, 4] {
                let d = Decomposition::new(&tree, k).unwrap();
                let counts = halo_counts(&tree, &d).unwrap();
                for r in 0..k {
                    let got = halo(&tree, &d, r).unwrap();
                    let want = brute_halo(&tree, &d, &p, &h, r);
                    assert!(!want.is_empty());
                    assert_eq!(got, want, "leaf {leaf}, k {k}, rank {r}");
                    let (a, b) = d.rank_range(r).unwrap();
                    assert_eq!(
                        counts[r],
                        RankLoad {
                            own: (b - a) as usize,
                            halo: want.len()
                        }
                    );
                }
            }
        }
        // Before smoothing lengths are set, nothing is within reach.
        let tree = Tree::build(&p).unwrap();
        let d = Decomposition::new(&tree, 2).unwrap();
        assert!(halo(&tree, &d, 0).unwrap().is_empty());
    }

    #[test]
    fn four_ranks_of_a_uniform_box_hold_a_quarter_and_a_thin_halo() {
        let n = 20_000;
        let p = points(n, 12);
        // h of the mean density for 48 neighbours: (4/3)π(2h)³ n = 48.
        let h = 0.5 * (48.0 / (4.0 / 3.0 * std::f64::consts::PI * n as f64)).cbrt();
        let mut tree = Tree::build(&p).unwrap();
        tree.set_smoothing_lengths(&vec![h; n], 2.0).unwrap();
        let d = Decomposition::new(&tree, 4).unwrap();
        let counts = halo_counts(&tree, &d).unwrap();
        for (r, c) in counts.iter().enumerate() {
            let (own, halo) = (c.own as f64 / n as f64, c.halo as f64 / n as f64);
            assert!(own <= 0.30, "rank {r}: own {own}");
            assert!(halo <= 0.15, "rank {r}: halo {halo}");
            assert!(halo > 0.0);
        }
        eprintln!("four ranks of {n}: {counts:?}");
    }
}
