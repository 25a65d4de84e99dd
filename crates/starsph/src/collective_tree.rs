//! The top of the k-d tree computed collectively, with the particles spread over `K` ranks, and
//! the exchange that gives every rank the particles of its subtrees.
//!
//! # What is computed
//! The serial tree ([`Tree`](crate::tree::Tree)) splits each node's particles at
//! `half = len / 2` in the total order "coordinate on the longest axis of the node's tight
//! bounding box (`f64::total_cmp`), then original index": the `half` smallest go to the left child
//! (heap node `2k + 1`), the rest to the right (`2k + 2`). The axis is x if `e_x ≥ e_y` and
//! `e_x ≥ e_z`, else y if `e_y ≥ e_z`, else z, for the box's edge lengths `e`. So the *set* of
//! particles of every node is a function of the set of (position, index) pairs alone, not of the
//! order in which the particles are stored, nor of how they are spread over ranks.
//! [`TopTree::build`] computes, for a cut depth `d`, every node above depth `d` exactly as the
//! serial tree does (its particle count, tight box, axis and split), and the subtree (`0..2^d`,
//! the nodes of depth `d` in heap order, which is tree order) of every local particle.
//! [`exchange`] then moves every particle to the rank that owns its subtree, for a map of
//! subtrees to ranks in contiguous runs (the runs of a
//! [`Decomposition`](crate::decomposition::Decomposition), or [`equal_count_owners`]).
//!
//! # The algorithm, level by level
//! All nodes of one level are handled together, so the number of collective rounds depends on the
//! depth, not on the number of nodes:
//! 1. **Boxes.** Each rank forms the box of its own particles in each node of the level; one
//!    minimum reduction of the `3 · 2^ℓ` lower corners and one maximum reduction of the upper
//!    corners give the tight boxes. Minima and maxima are exact, so the box and therefore the
//!    axis are the serial tree's (a zero's sign may differ, which changes no edge length
//!    comparison).
//! 2. **Selection.** A particle's key in a node is 96 bits: the 64 bits of its coordinate on the
//!    node's axis, mapped so that unsigned order is `f64::total_cmp` order, then the 32 bits of its
//!    original index. Keys are distinct, and the serial split puts the keys below the key of rank
//!    `half` to the left. The key of rank `half` is found by a radix selection with
//!    [`DIGIT_BITS`]-bit digits from the top: every node keeps a bracket `[lo, lo + 2^b)` holding
//!    that key and the number of its keys below `lo`; one round counts, per node, the keys of the
//!    bracket in each of its `2^DIGIT_BITS` sub-brackets (one sum reduction of `u64` counts for
//!    all active nodes of the level), and every rank narrows every bracket to the sub-bracket
//!    that holds rank `half`, from the same reduced counts. The first bracket already fixes the
//!    leading digits that the two faces of the node's box on the axis share (every key of the
//!    node starts with them), so a node of coincident points starts at the index bits. A node is
//!    done as soon as exactly `half` of its keys lie below `lo` (then `lo` separates the two
//!    children, whatever else lies in the bracket), at the latest when the bracket is one key:
//!    at most `96 / DIGIT_BITS = 24` rounds, 8 for coincident points. For particles spread in
//!    space the two keys on either side of the split differ within the first few digits of the
//!    coordinate: measured, 3–8 rounds per level for 10³–10⁵ uniform random points.
//! 3. **Routing.** Every particle compares its key with its node's threshold `lo` and moves to a
//!    child.
//!
//! Per level `ℓ` this is `2 + r_ℓ` reductions with `r_ℓ ≤ 24`, carrying `2 · 3 · 8 · 2^ℓ = 48 · 2^ℓ`
//! bytes of boxes and at most `2^DIGIT_BITS · 8 = 128` bytes per active node and round. The
//! whole top of depth `d` thus takes at most `26 d` reductions after the two that check the input,
//! and at most `(48 + 24 · 128) · 2^d ≈ 3 KiB · 2^d` bytes per rank; measured for 10⁵ uniform
//! random points cut at `d = 14`, 107 reductions and 5.3 MB (about `320 · 2^d` bytes).
//! [`TopTree::rounds`] and [`TopTree::reduced_bytes`] report what a build used. The local work
//! per round is one pass
//! over the rank's particles. A bisection (one bit per round) would send 8 bytes per node and
//! round but need up to 96 rounds per level; sample-based splitters need fewer rounds for large
//! nodes but an exact refinement afterwards, and the radix selection is exact from the start.
//!
//! # The exchange
//! [`exchange`] sends each particle (position, original index, subtree) to the owner of its
//! subtree with one [`Communicator::all_to_all`]; the receiver orders what it received by
//! (subtree, original index), an order that depends neither on `K` nor on how the particles were
//! spread, and reports where each of its subtrees starts.
//!
//! # What remains for bit-identical distributed sums
//! Each rank now holds exactly the particle *sets* of the serial tree's subtrees, but not their
//! serial *order*: inside a node, the serial tree orders the particles by
//! `select_nth_unstable_by`, whose result (which particle of the left half comes first) depends
//! on the order the particles arrived in. A rank building its subtree from the particles it
//! received sees them in another arrival order than the serial build did, so its tree order, and
//! with it the order of every sum over neighbours and every partial sum in tree order, would
//! differ from the serial run's, and so would the bits of the results. Identical sets give
//! identical neighbour *sets*, not identical sums. What is proposed: make the serial tree's order
//! canonical, a function of the set alone, by sorting every leaf's particles by original index
//! after the build (O(N log leaf_size), cheap beside the build). The node sets, and so the leaf
//! sets, already are canonical, so every leaf (and every subtree, whose order is the
//! concatenation of its leaves) would then be in the same order on every rank count. The
//! distributed build of a subtree is then the serial split applied to the received set, followed
//! by the same leaf sort: bit-identical tree order, and, with the order-fixed sums of
//! [`decomposition`](crate::decomposition), bit-identical global sums. The change alters the
//! serial tree order (not any node set), so the bits of today's serial results would change once.
//!
//! Dependencies: [`comm`](crate::comm), [`error`](crate::error), [`math`](crate::math).

use std::ops::Range;

use crate::comm::{from_ordered_bits, ordered_bits, Communicator, Plain};
use crate::error::{Error, Result};
use crate::math::{Aabb, Vec3};

/// Bits of the key decided per selection round: every active node sends `2^DIGIT_BITS` counts.
pub const DIGIT_BITS: u32 = 4;

const BUCKETS: usize = 1 << DIGIT_BITS;

/// Bits of a selection key: 64 of the coordinate, 32 of the original index.
const KEY_BITS: u32 = 96;

/// Depth of the serial tree of `particles` particles with leaves of at most `leaf_size`: the
/// smallest depth `D` with `⌈particles / 2^D⌉ ≤ leaf_size` (as in
/// [`Tree::build_with_leaf_size`](crate::tree::Tree::build_with_leaf_size)).
///
/// # Errors
/// [`Error::InvalidParameter`] naming `leaf_size` for `leaf_size = 0`.
pub fn tree_depth(particles: usize, leaf_size: usize) -> Result<u32> {
    if leaf_size == 0 {
        return Err(Error::InvalidParameter {
            name: "leaf_size".into(),
            message: "must be at least 1".into(),
        });
    }
    let mut depth = 0u32;
    while depth < usize::BITS - 1 && particles.div_ceil(1usize << depth) > leaf_size {
        depth += 1;
    }
    Ok(depth)
}

/// The selection key of a particle on `axis`: coordinate (total order), then original index.
fn split_key(p: &Vec3, axis: usize, index: u32) -> u128 {
    (u128::from(ordered_bits(p[axis])) << 32) | u128::from(index)
}

/// The first bracket of a node's selection: the keys of its particles all start with the bits
/// that the ordered bits of the box's two faces on `axis` share, whole digits of them.
fn start_bracket(bounds: &Aabb, axis: usize) -> (u128, u32) {
    let (a, b) = (ordered_bits(bounds.lo[axis]), ordered_bits(bounds.hi[axis]));
    let known = ((a ^ b).leading_zeros() / DIGIT_BITS) * DIGIT_BITS;
    if known == 0 {
        return (0, KEY_BITS);
    }
    let prefix = a & (u64::MAX << (64 - known));
    (u128::from(prefix) << 32, KEY_BITS - known)
}

/// The longest axis of a box, with the serial tree's tie rule.
fn longest_axis(b: &Aabb) -> usize {
    let e = b.extent();
    if e[0] >= e[1] && e[0] >= e[2] {
        0
    } else if e[1] >= e[2] {
        1
    } else {
        2
    }
}

/// One node above the cut, as the serial tree has it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TopNode {
    /// Number of particles in the node.
    pub len: usize,
    /// Tight bounding box of its particles ([`Aabb::EMPTY`] for an empty node).
    pub bounds: Aabb,
    /// The split axis (0, 1, 2 for x, y, z).
    pub axis: usize,
    /// Keys below go to the left child; 0 (nothing left) for a node of fewer than 2 particles.
    threshold: u128,
}

impl TopNode {
    /// True when the particle at `p` with original index `index` belongs to the left child.
    pub fn goes_left(&self, p: &Vec3, index: u32) -> bool {
        split_key(p, self.axis, index) < self.threshold
    }

    /// The split as (coordinate on [`TopNode::axis`], original index): a particle goes left when
    /// its (coordinate, index) is below this pair in the order (`f64::total_cmp`, index). `None`
    /// for a node of fewer than 2 particles (all of them go right, as in the serial tree, whose
    /// left child of such a node is empty).
    pub fn split(&self) -> Option<(f64, u32)> {
        if self.len < 2 {
            return None;
        }
        let coordinate = from_ordered_bits((self.threshold >> 32) as u64);
        Some((coordinate, (self.threshold & u128::from(u32::MAX)) as u32))
    }
}

/// The nodes above a cut depth `d` of the tree of all ranks' particles, the same on every rank
/// (module docs).
#[derive(Clone, Debug, PartialEq)]
pub struct TopTree {
    particles: usize,
    cut_depth: u32,
    /// The `2^d − 1` nodes above the cut, heap order.
    nodes: Vec<TopNode>,
    /// Particle count of each subtree (node of depth `d`), subtree order.
    subtree_len: Vec<usize>,
    rounds: usize,
    reduced_bytes: u64,
}

struct Selection {
    lo: u128,
    bits: u32,
    below: u64,
    half: u64,
    active: bool,
}

fn inconsistent(what: String) -> Error {
    Error::Communication { message: what }
}

impl TopTree {
    /// Computes collectively the top of the tree of all ranks' particles down to `cut_depth`
    /// (module docs). Each rank passes its own particles, `positions[i]` with original index
    /// `indices[i]`; together the ranks hold indices `0..N` once each, split among them in any
    /// way. Returns the top (identical on every rank) and the subtree of each local particle.
    /// `leaf_size` is the serial tree's: `cut_depth` may not exceed that tree's depth
    /// ([`tree_depth`]), so that every node above the cut is split in the serial tree too.
    ///
    /// Collective: every rank of `comm` must call it with the same `cut_depth` and `leaf_size`.
    ///
    /// # Errors
    /// On every rank alike: [`Error::InvalidParameter`] naming `particles` for no particles or
    /// more than the tree's 32-bit indices allow, `index` when the indices are not `0..N` once
    /// each (found by their maximum and sum, or by keys that coincide), `cut_depth` for a depth
    /// below which the serial tree does not reach, `leaf_size` for 0. On the rank that holds
    /// it: [`Error::InvalidParticle`] (by original index) for a coordinate that is not finite,
    /// [`Error::LengthMismatch`] for `indices` of another length than `positions`; the other
    /// ranks get [`Error::InvalidParameter`] naming `particles`. [`Error::Communication`] from
    /// `comm`.
    pub fn build<C: Communicator>(
        comm: &C,
        positions: &[Vec3],
        indices: &[u32],
        cut_depth: u32,
        leaf_size: usize,
    ) -> Result<(TopTree, Vec<u32>)> {
        let mut rounds = 0usize;
        let mut reduced_bytes = 0u64;

        // Local checks, reported collectively so that every rank stops alike.
        let local_error = if indices.len() != positions.len() {
            Some(Error::LengthMismatch {
                what: "indices",
                found: indices.len(),
                expected: positions.len(),
            })
        } else {
            positions
                .iter()
                .zip(indices)
                .find_map(|(p, &index)| {
                    (0..3)
                        .find(|&k| !p[k].is_finite())
                        .map(|k| (p[k], k, index))
                })
                .map(|(value, k, index)| Error::InvalidParticle {
                    index: index as usize,
                    field: ["x", "y", "z"][k],
                    value,
                    reason: "not a finite number",
                })
        };
        let index_sum: u64 = indices.iter().map(|&i| u64::from(i)).sum();
        let mut head = [
            positions.len() as u64,
            u64::from(local_error.is_some()),
            index_sum,
        ];
        comm.all_reduce_sum_u64(&mut head)?;
        let mut max_index = [indices.iter().map(|&i| f64::from(i)).fold(-1.0, f64::max)];
        comm.all_reduce_max_f64(&mut max_index)?;
        rounds += 2;
        reduced_bytes += 4 * 8;
        if let Some(e) = local_error {
            return Err(e);
        }
        if head[1] > 0 {
            return Err(Error::InvalidParameter {
                name: "particles".into(),
                message: format!("{} rank(s) hold invalid particles", head[1]),
            });
        }
        let n = head[0];
        if n == 0 {
            return Err(Error::InvalidParameter {
                name: "particles".into(),
                message: "no particles".into(),
            });
        }
        if n > u64::from(u32::MAX / 2) {
            return Err(Error::InvalidParameter {
                name: "particles".into(),
                message: format!("{n} particles exceed the tree's 32-bit indices"),
            });
        }
        if max_index[0] != (n - 1) as f64 || head[2] != n * (n - 1) / 2 {
            return Err(Error::InvalidParameter {
                name: "index".into(),
                message: format!(
                    "the original indices of the {n} particles are not 0..{n} once each (largest {}, sum {})",
                    max_index[0], head[2]
                ),
            });
        }
        let n = n as usize;
        let depth = tree_depth(n, leaf_size)?;
        if cut_depth > depth {
            return Err(Error::InvalidParameter {
                name: "cut_depth".into(),
                message: format!(
                    "{cut_depth} is below the tree of {n} particles with leaves of {leaf_size} (depth {depth})"
                ),
            });
        }

        let mut node = vec![0u32; positions.len()];
        let mut lens = vec![n];
        let mut nodes = Vec::with_capacity((1usize << cut_depth) - 1);
        let mut keys = vec![0u128; positions.len()];
        for _level in 0..cut_depth {
            let m = lens.len();
            // 1. Tight boxes.
            let mut lo = vec![f64::INFINITY; 3 * m];
            let mut hi = vec![f64::NEG_INFINITY; 3 * m];
            for (p, &j) in positions.iter().zip(&node) {
                let b = 3 * j as usize;
                for k in 0..3 {
                    lo[b + k] = lo[b + k].min(p[k]);
                    hi[b + k] = hi[b + k].max(p[k]);
                }
            }
            comm.all_reduce_min_f64(&mut lo)?;
            comm.all_reduce_max_f64(&mut hi)?;
            rounds += 2;
            reduced_bytes += 2 * 8 * 3 * m as u64;
            let mut level: Vec<TopNode> = (0..m)
                .map(|j| {
                    let bounds = Aabb {
                        lo: [lo[3 * j], lo[3 * j + 1], lo[3 * j + 2]],
                        hi: [hi[3 * j], hi[3 * j + 1], hi[3 * j + 2]],
                    };
                    TopNode {
                        len: lens[j],
                        bounds,
                        axis: longest_axis(&bounds),
                        threshold: 0,
                    }
                })
                .collect();
            for ((key, p), (&j, &index)) in
                keys.iter_mut().zip(positions).zip(node.iter().zip(indices))
            {
                *key = split_key(p, level[j as usize].axis, index);
            }

            // 2. Radix selection of the key of rank `half` in every node of the level.
            let mut sel: Vec<Selection> = level
                .iter()
                .map(|t| {
                    let (lo, bits) = start_bracket(&t.bounds, t.axis);
                    Selection {
                        lo,
                        bits,
                        below: 0,
                        half: (t.len / 2) as u64,
                        active: t.len >= 2,
                    }
                })
                .collect();
            let mut slot = vec![usize::MAX; m];
            let mut first_round = true;
            loop {
                let active: Vec<usize> = (0..m).filter(|&j| sel[j].active).collect();
                if active.is_empty() {
                    break;
                }
                slot.iter_mut().for_each(|s| *s = usize::MAX);
                for (s, &j) in active.iter().enumerate() {
                    slot[j] = s;
                }
                let mut counts = vec![0u64; active.len() * BUCKETS];
                for (&key, &j) in keys.iter().zip(&node) {
                    let s = slot[j as usize];
                    if s == usize::MAX {
                        continue;
                    }
                    let st = &sel[j as usize];
                    if key >= st.lo && (key - st.lo) >> st.bits == 0 {
                        let digit = ((key - st.lo) >> (st.bits - DIGIT_BITS)) as usize;
                        counts[s * BUCKETS + digit] += 1;
                    }
                }
                comm.all_reduce_sum_u64(&mut counts)?;
                rounds += 1;
                reduced_bytes += 8 * counts.len() as u64;
                for (s, &j) in active.iter().enumerate() {
                    let c = &counts[s * BUCKETS..(s + 1) * BUCKETS];
                    let st = &mut sel[j];
                    if first_round && c.iter().sum::<u64>() != lens[j] as u64 {
                        return Err(inconsistent(format!(
                            "node {} of {} particles: the ranks count {} of them",
                            m - 1 + j,
                            lens[j],
                            c.iter().sum::<u64>()
                        )));
                    }
                    let target = st.half - st.below;
                    let mut cum = 0u64;
                    let mut pick = None;
                    for (d, &x) in c.iter().enumerate() {
                        if cum + x > target {
                            pick = Some(d);
                            break;
                        }
                        cum += x;
                    }
                    let Some(d) = pick else {
                        return Err(inconsistent(format!(
                            "node {}: the counts of the selection do not hold rank {}",
                            m - 1 + j,
                            st.half
                        )));
                    };
                    st.bits -= DIGIT_BITS;
                    st.lo += (d as u128) << st.bits;
                    st.below += cum;
                    if st.below == st.half {
                        st.active = false;
                    } else if st.bits == 0 {
                        return Err(Error::InvalidParameter {
                            name: "index".into(),
                            message: format!(
                                "node {}: several particles have the same position and original index {}",
                                m - 1 + j,
                                (st.lo & u128::from(u32::MAX)) as u32
                            ),
                        });
                    }
                }
                first_round = false;
            }
            for (t, st) in level.iter_mut().zip(&sel) {
                if t.len >= 2 {
                    t.threshold = st.lo;
                }
            }

            // 3. Routing to the children.
            for (j, &key) in node.iter_mut().zip(&keys) {
                let right = key >= level[*j as usize].threshold;
                *j = 2 * *j + u32::from(right);
            }
            lens = lens.iter().flat_map(|&l| [l / 2, l - l / 2]).collect();
            nodes.extend(level);
        }
        Ok((
            TopTree {
                particles: n,
                cut_depth,
                nodes,
                subtree_len: lens,
                rounds,
                reduced_bytes,
            },
            node,
        ))
    }

    /// Number of particles over all ranks.
    pub fn particles(&self) -> usize {
        self.particles
    }

    /// The cut depth `d`.
    pub fn cut_depth(&self) -> u32 {
        self.cut_depth
    }

    /// Number of subtrees, `2^d`.
    pub fn subtree_count(&self) -> usize {
        self.subtree_len.len()
    }

    /// Node `node` above the cut (heap order, `node < 2^d − 1`); `None` below.
    pub fn node(&self, node: usize) -> Option<&TopNode> {
        self.nodes.get(node)
    }

    /// Particle count of each subtree, in subtree order.
    pub fn subtree_lengths(&self) -> &[usize] {
        &self.subtree_len
    }

    /// The subtree of the particle at `p` with original index `index`, found from the root.
    pub fn subtree_of(&self, p: &Vec3, index: u32) -> usize {
        let mut k = 0usize;
        while let Some(t) = self.nodes.get(k) {
            k = 2 * k + if t.goes_left(p, index) { 1 } else { 2 };
        }
        k - self.nodes.len()
    }

    /// Collective reductions the build used.
    pub fn rounds(&self) -> usize {
        self.rounds
    }

    /// Bytes this rank contributed to the reductions of the build.
    pub fn reduced_bytes(&self) -> u64 {
        self.reduced_bytes
    }
}

/// A map of subtrees to ranks balancing particle counts: subtree `s` goes to the rank whose
/// share `[r N / K, (r + 1) N / K)` of the tree order holds the subtree's middle particle.
/// Contiguous runs; a rank may own none when there are fewer subtrees than ranks.
///
/// # Errors
/// [`Error::InvalidParameter`] naming `ranks` for `ranks = 0`.
pub fn equal_count_owners(top: &TopTree, ranks: usize) -> Result<Vec<usize>> {
    if ranks == 0 {
        return Err(Error::InvalidParameter {
            name: "ranks".into(),
            message: "must be at least 1".into(),
        });
    }
    let n = top.particles as u128;
    let mut start = 0u128;
    Ok(top
        .subtree_len
        .iter()
        .map(|&len| {
            let middle = start + len as u128 / 2;
            start += len as u128;
            ((middle * ranks as u128 / n) as usize).min(ranks - 1)
        })
        .collect())
}

/// One particle on its way to the owner of its subtree.
#[derive(Clone, Copy, Debug)]
#[repr(C)]
struct Routed {
    subtree: u32,
    index: u32,
    position: Vec3,
}

// SAFETY: `repr(C)` lays out two `u32` (bytes 0..8) and then three `f64` (8..32, aligned to 8)
// without gaps, so there is no padding (the size is checked below), and every bit pattern of the
// fields is a valid `u32` or `f64`.
unsafe impl Plain for Routed {}
const _: () = assert!(std::mem::size_of::<Routed>() == 32);

/// The particles a rank holds after [`exchange`]: those of its subtrees, ordered by
/// (subtree, original index).
#[derive(Clone, Debug, PartialEq)]
pub struct RankParticles {
    /// The subtrees of this rank, a run of consecutive subtree numbers.
    pub subtrees: Range<usize>,
    /// Where each subtree starts in `positions` and `indices` (`subtrees.len() + 1` entries, the
    /// last the particle count).
    pub subtree_start: Vec<usize>,
    /// Positions.
    pub positions: Vec<Vec3>,
    /// Original indices.
    pub indices: Vec<u32>,
}

/// Sends every local particle to the owner of its subtree (`owners[s]` for subtree `s`, a
/// non-decreasing map of the `2^d` subtrees to ranks, the same on every rank) with one
/// all-to-all, and returns what this rank then holds. `subtree` is the subtree of each local
/// particle, as [`TopTree::build`] returned it.
///
/// Collective: every rank of `comm` must call it.
///
/// # Errors
/// [`Error::LengthMismatch`] for `indices` or `subtree` of another length than `positions`, or
/// `owners` of another length than the subtree count; [`Error::InvalidParameter`] naming
/// `owners` for a rank out of range or a map that is not in contiguous runs, `subtree` for a
/// subtree out of range, on the rank that passed it; the other ranks then get
/// [`Error::InvalidParameter`] naming `owners` (a first reduction tells every rank whether all
/// inputs are valid, so that all stop alike); [`Error::Communication`] from `comm`.
pub fn exchange<C: Communicator>(
    comm: &C,
    top: &TopTree,
    owners: &[usize],
    positions: &[Vec3],
    indices: &[u32],
    subtree: &[u32],
) -> Result<RankParticles> {
    let size = comm.size();
    let count = top.subtree_count();
    let checked = check_exchange(size, count, owners, positions, indices, subtree);
    let mut bad = [u64::from(checked.is_err())];
    comm.all_reduce_sum_u64(&mut bad)?;
    checked?;
    if bad[0] > 0 {
        return Err(Error::InvalidParameter {
            name: "owners".into(),
            message: format!("{} rank(s) passed invalid input to the exchange", bad[0]),
        });
    }
    let mut send: Vec<Vec<Routed>> = vec![Vec::new(); size];
    for ((&position, &index), &s) in positions.iter().zip(indices).zip(subtree) {
        send[owners[s as usize]].push(Routed {
            subtree: s,
            index,
            position,
        });
    }
    let received = comm.all_to_all(send)?;
    let rank = comm.rank();
    let first = owners.partition_point(|&r| r < rank);
    let last = owners.partition_point(|&r| r <= rank);
    let mut all: Vec<Routed> = received.into_iter().flatten().collect();
    all.sort_unstable_by_key(|q| (q.subtree, q.index));
    let mut subtree_start = Vec::with_capacity(last - first + 1);
    let mut at = 0usize;
    for s in first..last {
        subtree_start.push(at);
        at += all[at..].partition_point(|q| q.subtree as usize == s);
    }
    subtree_start.push(at);
    if at != all.len() {
        return Err(Error::Communication {
            message: format!(
                "exchange on rank {rank}: received particles of subtrees this rank does not own"
            ),
        });
    }
    Ok(RankParticles {
        subtrees: first..last,
        subtree_start,
        positions: all.iter().map(|q| q.position).collect(),
        indices: all.iter().map(|q| q.index).collect(),
    })
}

fn check_exchange(
    size: usize,
    count: usize,
    owners: &[usize],
    positions: &[Vec3],
    indices: &[u32],
    subtree: &[u32],
) -> Result<()> {
    crate::error::check_lengths(
        positions.len(),
        &[("indices", indices.len()), ("subtree", subtree.len())],
    )?;
    crate::error::check_lengths(count, &[("owners", owners.len())])?;
    if let Some((s, &r)) = owners.iter().enumerate().find(|&(_, &r)| r >= size) {
        return Err(Error::InvalidParameter {
            name: "owners".into(),
            message: format!("subtree {s}: rank {r} of {size} ranks"),
        });
    }
    if let Some(s) = (1..owners.len()).find(|&s| owners[s] < owners[s - 1]) {
        return Err(Error::InvalidParameter {
            name: "owners".into(),
            message: format!(
                "subtree {s}: rank {} after rank {}; the runs must be contiguous",
                owners[s],
                owners[s - 1]
            ),
        });
    }
    if let Some(&s) = subtree.iter().find(|&&s| s as usize >= count) {
        return Err(Error::InvalidParameter {
            name: "subtree".into(),
            message: format!("subtree {s} of {count}"),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::comm::{run_ranks, SingleProcess};
    use crate::decomposition::Decomposition;
    use crate::tree::Tree;

    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (*seed >> 11) as f64 / (1u64 << 53) as f64
    }

    /// A uniform background, a clump 10³ denser in length, a thin sheet (equal z) and a group of
    /// coincident points.
    fn clustered(n: usize, seed: u64) -> Vec<Vec3> {
        let mut s = seed;
        (0..n)
            .map(|i| match i % 4 {
                0 => [lcg(&mut s), lcg(&mut s), lcg(&mut s)],
                1 => [
                    0.3 + 1e-3 * lcg(&mut s),
                    0.3 + 1e-3 * lcg(&mut s),
                    0.3 + 1e-3 * lcg(&mut s),
                ],
                2 => [lcg(&mut s), lcg(&mut s), 0.7],
                _ if i % 40 == 3 => [0.6, 0.6, 0.6],
                _ => [lcg(&mut s), lcg(&mut s), lcg(&mut s)],
            })
            .collect()
    }

    /// Equal coordinates everywhere: a coarse lattice with repeated sites, signed zeros and ties
    /// of the longest axis.
    fn ties(n: usize) -> Vec<Vec3> {
        (0..n)
            .map(|i| {
                let z = if i % 3 == 0 { -0.0 } else { 0.0 };
                [
                    (i % 5) as f64,
                    ((i / 5) % 5) as f64,
                    z + ((i / 50) % 2) as f64,
                ]
            })
            .collect()
    }

    /// All particles at one point but two.
    fn coincident(n: usize) -> Vec<Vec3> {
        let mut p = vec![[0.25, -1.0, 3.0]; n];
        p[n / 3] = [0.25, -1.0, 3.5];
        p[n - 1] = [-2.0, -1.0, 3.0];
        p
    }

    /// The original indices of each subtree of the serial tree at depth `d`, sorted.
    fn serial_sets(tree: &Tree, d: u32) -> Vec<Vec<u32>> {
        (0..1usize << d)
            .map(|s| {
                let (a, b) = tree.node_range((1 << d) - 1 + s);
                let mut v = tree.order()[a as usize..b as usize].to_vec();
                v.sort_unstable();
                v
            })
            .collect()
    }

    /// The indices each of `k` ranks starts with: at random (`mode` 0), all on the last rank
    /// (1), or in contiguous blocks (2); each rank's list in a scrambled order.
    fn split(n: usize, k: usize, seed: u64, mode: usize) -> Vec<Vec<u32>> {
        let mut s = seed;
        let mut parts = vec![Vec::new(); k];
        for i in 0..n {
            let r = match mode {
                0 => ((lcg(&mut s) * k as f64) as usize).min(k - 1),
                1 => k - 1,
                _ => i * k / n,
            };
            parts[r].push(i as u32);
        }
        for part in &mut parts {
            for i in (1..part.len()).rev() {
                let j = ((lcg(&mut s) * (i + 1) as f64) as usize).min(i);
                part.swap(i, j);
            }
        }
        parts
    }

    /// Runs the build and the exchange on `parts.len()` ranks; `owners` from the top when `None`.
    fn distributed(
        p: &[Vec3],
        parts: &[Vec<u32>],
        d: u32,
        leaf: usize,
        owners: Option<&[usize]>,
    ) -> Vec<(TopTree, Vec<usize>, RankParticles)> {
        run_ranks(parts.len(), |c| {
            let mine = &parts[c.rank()];
            let pos: Vec<Vec3> = mine.iter().map(|&i| p[i as usize]).collect();
            let (top, subtree) = TopTree::build(&c, &pos, mine, d, leaf)?;
            for ((q, &i), &s) in pos.iter().zip(mine).zip(&subtree) {
                assert_eq!(top.subtree_of(q, i), s as usize);
            }
            let own = match owners {
                Some(o) => o.to_vec(),
                None => equal_count_owners(&top, c.size())?,
            };
            let held = exchange(&c, &top, &own, &pos, mine, &subtree)?;
            Ok::<_, Error>((top, own, held))
        })
        .unwrap()
        .into_iter()
        .map(|r| r.unwrap())
        .collect()
    }

    /// Checks every rank's subtrees against the serial tree and returns rank 0's top.
    fn check_against_serial(
        tree: &Tree,
        p: &[Vec3],
        results: &[(TopTree, Vec<usize>, RankParticles)],
        d: u32,
        what: &str,
    ) -> TopTree {
        let sets = serial_sets(tree, d);
        let top = &results[0].0;
        assert_eq!(top.subtree_count(), 1 << d);
        for k in 0..(1usize << d) - 1 {
            let node = top.node(k).unwrap();
            let (a, b) = tree.node_range(k);
            assert_eq!(node.len, (b - a) as usize, "{what}: node {k}");
            assert_eq!(node.bounds, tree.node_bounds(k), "{what}: node {k}");
            assert_eq!(node.split().is_some(), node.len >= 2);
        }
        assert!(top.node((1 << d) - 1).is_none());
        assert!(
            top.rounds() <= 4 + 26 * d as usize,
            "{what}: {} rounds",
            top.rounds()
        );
        let mut covered = 0;
        for (r, (t, owners, held)) in results.iter().enumerate() {
            assert_eq!(t, top, "{what}: rank {r}'s top");
            assert_eq!(owners, &results[0].1);
            assert_eq!(held.subtrees.start, owners.partition_point(|&o| o < r));
            assert_eq!(held.subtrees.end, owners.partition_point(|&o| o <= r));
            assert_eq!(held.subtree_start.len(), held.subtrees.len() + 1);
            for (j, s) in held.subtrees.clone().enumerate() {
                let range = held.subtree_start[j]..held.subtree_start[j + 1];
                assert_eq!(
                    held.indices[range.clone()],
                    sets[s][..],
                    "{what}: rank {r}, subtree {s}"
                );
                assert_eq!(top.subtree_lengths()[s], sets[s].len());
                for t in range {
                    assert_eq!(held.positions[t], p[held.indices[t] as usize]);
                }
            }
            covered += held.indices.len();
        }
        assert_eq!(covered, p.len(), "{what}");
        top.clone()
    }

    #[test]
    fn collective_subtrees_are_the_serial_tree_s_for_every_rank_count_and_split() {
        let leaf = 6;
        let sets: [(&str, Vec<Vec3>); 3] = [
            ("clustered", clustered(300, 7)),
            ("ties", ties(211)),
            ("coincident", coincident(150)),
        ];
        for (name, p) in &sets {
            let tree = Tree::build_with_leaf_size(p, leaf).unwrap();
            let depth = tree_depth(p.len(), leaf).unwrap();
            assert_eq!(depth, tree.depth());
            for d in [0, 1, depth / 2 + 1, depth] {
                let single = {
                    let all: Vec<u32> = (0..p.len() as u32).rev().collect();
                    let pos: Vec<Vec3> = all.iter().map(|&i| p[i as usize]).collect();
                    TopTree::build(&SingleProcess, &pos, &all, d, leaf)
                        .unwrap()
                        .0
                };
                for k in 1..=4 {
                    for mode in [0, 1, 2] {
                        let parts = split(p.len(), k, 11 + k as u64, mode);
                        let what = format!("{name}, d = {d}, K = {k}, split {mode}");
                        let results = distributed(p, &parts, d, leaf, None);
                        let top = check_against_serial(&tree, p, &results, d, &what);
                        assert_eq!(top, single, "{what}: the top differs from one rank's");
                    }
                }
            }
        }
    }

    #[test]
    fn collective_small_sets_with_empty_and_single_particle_nodes() {
        // Leaves of one particle: nodes of 1 and 0 particles above and at the cut, ranks with
        // no particles.
        for n in 1..=9 {
            let p = clustered(n, 5 + n as u64);
            let tree = Tree::build_with_leaf_size(&p, 1).unwrap();
            for d in 0..=tree.depth() {
                for k in [1, 3] {
                    let parts = split(n, k, 3, 0);
                    let results = distributed(&p, &parts, d, 1, None);
                    check_against_serial(&tree, &p, &results, d, &format!("N = {n}, d = {d}"));
                }
            }
        }
    }

    #[test]
    fn collective_exchange_with_a_decomposition_s_runs() {
        // The owners taken from a Decomposition of the serial tree: each rank ends up with
        // exactly that rank's tree-order range.
        let p = clustered(400, 21);
        let tree = Tree::build_with_leaf_size(&p, 4).unwrap();
        for k in 2..=4 {
            let dec = Decomposition::new(&tree, k).unwrap();
            let d = dec.cut_depth();
            let mut owners = vec![0; dec.subtree_count()];
            for r in 0..k {
                for s in dec.rank_subtrees(r).unwrap() {
                    owners[s] = r;
                }
            }
            let parts = split(p.len(), k, 99, 0);
            let results = distributed(&p, &parts, d, 4, Some(&owners));
            check_against_serial(&tree, &p, &results, d, &format!("K = {k}"));
            for (r, (_, _, held)) in results.iter().enumerate() {
                let (a, b) = dec.rank_range(r).unwrap();
                let mut expected = tree.order()[a as usize..b as usize].to_vec();
                expected.sort_unstable();
                let mut got = held.indices.clone();
                got.sort_unstable();
                assert_eq!(got, expected, "K = {k}, rank {r}");
            }
        }
    }

    #[test]
    fn collective_bad_input_fails_on_every_rank() {
        let p = clustered(64, 1);
        let parts = split(64, 3, 2, 0);
        let run = |bad: usize| {
            run_ranks(3, |c| {
                let mut mine = parts[c.rank()].clone();
                let mut pos: Vec<Vec3> = mine.iter().map(|&i| p[i as usize]).collect();
                match bad {
                    0 if c.rank() == 1 => pos[0][2] = f64::NAN,
                    1 if c.rank() == 2 => mine[0] = parts[0][0],
                    _ => {}
                }
                let depth = if bad == 2 { 9 } else { 2 };
                TopTree::build(&c, &pos, &mine, depth, 4).map(|_| ())
            })
            .unwrap()
        };
        // A NaN coordinate: its rank names the particle, the others the particles.
        let out = run(0);
        let nan_index = parts[1][0] as usize;
        assert!(
            matches!(&out[1], Err(Error::InvalidParticle { index, field: "z", .. }) if *index == nan_index)
        );
        for r in [0, 2] {
            assert!(
                matches!(&out[r], Err(Error::InvalidParameter { name, .. }) if name == "particles")
            );
        }
        // A duplicated index.
        for o in run(1) {
            assert!(matches!(o, Err(Error::InvalidParameter { name, .. }) if name == "index"));
        }
        // A cut below the tree's depth (64 particles, leaves of 4: depth 4).
        for o in run(2) {
            let e = o.unwrap_err();
            assert!(e.to_string().contains("depth 4"), "{e}");
            assert!(matches!(e, Error::InvalidParameter { name, .. } if name == "cut_depth"));
        }
        // Owners not in contiguous runs, and a rank out of range.
        for owners in [vec![0, 1, 0, 2], vec![0, 1, 2, 3]] {
            let out = run_ranks(3, |c| {
                let mine = &parts[c.rank()];
                let pos: Vec<Vec3> = mine.iter().map(|&i| p[i as usize]).collect();
                let (top, subtree) = TopTree::build(&c, &pos, mine, 2, 4)?;
                exchange(&c, &top, &owners, &pos, mine, &subtree).map(|_| ())
            })
            .unwrap();
            for o in out {
                let e = o.unwrap_err();
                assert!(
                    matches!(&e, Error::InvalidParameter { name, .. } if name == "owners"),
                    "{e}"
                );
            }
        }
        assert!(
            matches!(tree_depth(5, 0), Err(Error::InvalidParameter { name, .. }) if name == "leaf_size")
        );
    }

    #[test]
    fn collective_coincident_points_select_on_the_index_bits_only() {
        // All at one point: the box fixes the 64 coordinate bits, so each level takes its two box
        // reductions and 32 / DIGIT_BITS = 8 selection rounds at most.
        let p = vec![[0.5, -0.25, 1e-300]; 200];
        let tree = Tree::build_with_leaf_size(&p, 3).unwrap();
        let d = tree.depth();
        let parts = split(p.len(), 3, 4, 0);
        let results = distributed(&p, &parts, d, 3, None);
        let top = check_against_serial(&tree, &p, &results, d, "one point");
        assert_eq!(top.rounds(), 2 + 10 * d as usize);
    }

    #[test]
    fn collective_ordered_bits_follow_total_order() {
        let v = [
            f64::NEG_INFINITY,
            -1e300,
            -1.0,
            -f64::MIN_POSITIVE,
            -0.0,
            0.0,
            f64::MIN_POSITIVE,
            1.0,
            f64::INFINITY,
        ];
        for w in v.windows(2) {
            assert!(ordered_bits(w[0]) < ordered_bits(w[1]), "{} {}", w[0], w[1]);
        }
        for x in v {
            assert_eq!(from_ordered_bits(ordered_bits(x)).to_bits(), x.to_bits());
        }
    }
}
