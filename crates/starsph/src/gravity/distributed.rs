//! The tree code of [`BarnesHut`] on particles spread over ranks, bit-identical to the serial
//! [`BarnesHut::compute_in`] for any number of ranks.
//!
//! # The distributed tree
//! The top of the serial gravity tree (leaf size [`BarnesHut::leaf_size`]) is computed
//! collectively down to a cut depth c = min(⌈log₂ 8K⌉, group depth, tree depth)
//! ([`TopTree::build`]); every particle moves to the owner of its subtree
//! ([`equal_count_owners`]), and each rank rebuilds its subtrees alone
//! ([`Tree::build_with_depth`]): they are the serial tree's subtrees, in its order, so that the
//! global tree index ("key") of a particle is the start of its subtree plus its index there.
//! The moments of the nodes of a subtree are computed as the serial tree's (the same particles,
//! in the same order, the same formulas); the roots of all subtrees are sent to every rank, which
//! combines them upward to the root as the serial tree does (Barnes & Hut 1986, Nature 324, 446:
//! the moments of a node from its children's).
//!
//! Since c is at most the group depth, every group of the walk lies inside one subtree, on one
//! rank; and since c is at most the depth of the momentum sums, every node of those sums too.
//!
//! Dependencies: [`comm`](crate::comm), [`collective_tree`](crate::collective_tree),
//! [`tree`](crate::tree), [`super::barnes_hut`].

use std::ops::Range;

use super::barnes_hut::{group_depth, moments, open2, parent_moments, BarnesHut, Node};
use super::softening::Softening;
use crate::collective_tree::{equal_count_owners, tree_depth, TopTree};
use crate::comm::{Communicator, Plain};
use crate::error::{check_lengths, Error, Result};
use crate::math::{Aabb, Vec3};
use crate::tree::Tree;

/// Subtrees per rank aimed at by the cut depth (⌈log₂ 8K⌉).
const SUBTREES_PER_RANK: usize = 8;

/// `⌈log₂ n⌉` for `n ≥ 1`.
fn ceil_log2(n: usize) -> u32 {
    n.next_power_of_two().trailing_zeros()
}

fn comm_error(message: String) -> Error {
    Error::Communication { message }
}

/// Counts the bytes a rank sends to the others.
#[derive(Default)]
pub(super) struct Sender {
    pub(super) bytes_sent: u64,
}

impl Sender {
    /// An all-to-all of `comm`, its bytes to other ranks counted.
    pub(super) fn all_to_all<C: Communicator, T: Plain>(
        &mut self,
        comm: &C,
        send: Vec<Vec<T>>,
    ) -> Result<Vec<Vec<T>>> {
        let rank = comm.rank();
        self.bytes_sent += send
            .iter()
            .enumerate()
            .filter(|&(r, _)| r != rank)
            .map(|(_, v)| (v.len() * std::mem::size_of::<T>()) as u64)
            .sum::<u64>();
        comm.all_to_all(send)
    }
}

/// One own subtree of a rank.
pub(super) struct Subtree {
    /// Its number at the cut depth.
    pub(super) number: usize,
    /// The subtree alone (its particles in the serial tree order).
    pub(super) tree: Tree,
    /// Key (serial tree index) of its first particle.
    pub(super) key_start: usize,
    /// Index of its first particle in the rank's own arrays.
    pub(super) offset: usize,
    /// Moments of its nodes, local heap order.
    pub(super) nodes: Vec<Node>,
}

/// The gravity tree of all ranks as one rank holds it: the top (down to and including the
/// subtree roots, on every rank alike) and the own subtrees, with the own particles in the
/// serial tree order.
pub(super) struct DistributedTree {
    /// Particles of all ranks.
    pub(super) n: usize,
    /// Depth of the whole tree.
    pub(super) depth: u32,
    /// The cut depth.
    pub(super) cut: u32,
    /// The own subtrees, a run of consecutive numbers.
    pub(super) subtrees: Range<usize>,
    /// The own subtrees, in order.
    pub(super) sub: Vec<Subtree>,
    /// Moments of the `2^(c+1) − 1` nodes down to the cut depth, heap order.
    pub(super) top_nodes: Vec<Node>,
    /// Their boxes.
    pub(super) top_boxes: Vec<Aabb>,
    /// Own particles in key order: keys, original indices, coordinates, masses, h.
    pub(super) key: Vec<u32>,
    pub(super) index: Vec<u32>,
    pub(super) x: Vec<f64>,
    pub(super) y: Vec<f64>,
    pub(super) z: Vec<f64>,
    pub(super) m: Vec<f64>,
    pub(super) h: Vec<f64>,
}

/// The depth and the position in its level of heap node `k`.
pub(super) fn level_of(k: usize) -> (u32, usize) {
    let d = (k + 1).ilog2();
    (d, k + 1 - (1usize << d))
}

impl DistributedTree {
    /// The heap index in the whole tree of node `j` (local heap order) of subtree `s`.
    pub(super) fn global_index(&self, s: usize, j: usize) -> usize {
        let (dl, p) = level_of(j);
        (1usize << (self.cut + dl)) - 1 + (s << dl) + p
    }

    /// For a node `k` of the whole tree below the cut: its subtree and its local heap index.
    pub(super) fn local_index(&self, k: usize) -> (usize, usize) {
        let (d, p) = level_of(k);
        let dl = d - self.cut;
        (p >> dl, (1usize << dl) - 1 + (p & ((1usize << dl) - 1)))
    }

    /// The moments and box of node `k` of the whole tree when this rank holds it (top or own).
    pub(super) fn node(&self, k: usize) -> Option<(&Node, Aabb)> {
        if k < self.top_nodes.len() {
            return Some((&self.top_nodes[k], self.top_boxes[k]));
        }
        let (s, j) = self.local_index(k);
        let sub = self.sub.get(s.checked_sub(self.subtrees.start)?)?;
        let node = sub.nodes.get(j)?;
        Some((node, sub.tree.node_bounds(j)))
    }
}

/// Record of a particle routed to its owner: original index, subtree, x, y, z, m, h.
type Routed = [f64; 7];

/// Record of a subtree root: subtree number, 13 moments, 6 box bounds.
type RootRecord = [f64; 20];

fn node_to_record(s: usize, n: &Node, b: &Aabb) -> RootRecord {
    [
        s as f64, n.mass, n.com[0], n.com[1], n.com[2], n.quad[0], n.quad[1], n.quad[2], n.quad[3],
        n.quad[4], n.quad[5], n.h_max, n.h_min, n.open2, b.lo[0], b.lo[1], b.lo[2], b.hi[0],
        b.hi[1], b.hi[2],
    ]
}

fn record_to_node(r: &RootRecord) -> (Node, Aabb) {
    (
        Node {
            mass: r[1],
            com: [r[2], r[3], r[4]],
            quad: [r[5], r[6], r[7], r[8], r[9], r[10]],
            h_max: r[11],
            h_min: r[12],
            open2: r[13],
        },
        Aabb {
            lo: [r[14], r[15], r[16]],
            hi: [r[17], r[18], r[19]],
        },
    )
}

/// Builds the distributed gravity tree of `solver` from each rank's share (any split) and the
/// moments of its nodes (module docs). Collective.
pub(super) fn build_tree<C: Communicator, S: Softening>(
    solver: &BarnesHut<S>,
    comm: &C,
    sender: &mut Sender,
    positions: &[Vec3],
    masses: &[f64],
    smoothing_lengths: &[f64],
    indices: &[u32],
) -> Result<DistributedTree> {
    check_lengths(
        positions.len(),
        &[
            ("masses", masses.len()),
            ("smoothing_lengths", smoothing_lengths.len()),
            ("indices", indices.len()),
        ],
    )?;
    let mut total = [positions.len() as u64];
    comm.all_reduce_sum_u64(&mut total)?;
    let n = total[0] as usize;
    let depth = tree_depth(n, solver.leaf_size)?;
    let cut = ceil_log2(SUBTREES_PER_RANK * comm.size())
        .min(group_depth(n, depth, solver.group_size))
        .min(depth);
    let (top, subtree) = TopTree::build(comm, positions, indices, cut, solver.leaf_size)?;
    let owners = equal_count_owners(&top, comm.size())?;
    let rank = comm.rank();

    let mut send: Vec<Vec<Routed>> = vec![Vec::new(); comm.size()];
    for i in 0..positions.len() {
        let s = subtree[i] as usize;
        let p = positions[i];
        send[owners[s]].push([
            f64::from(indices[i]),
            s as f64,
            p[0],
            p[1],
            p[2],
            masses[i],
            smoothing_lengths[i],
        ]);
    }
    let mut mine: Vec<Routed> = sender
        .all_to_all(comm, send)?
        .into_iter()
        .flatten()
        .collect();
    mine.sort_unstable_by(|a, b| {
        (a[1], a[0])
            .partial_cmp(&(b[1], b[0]))
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    let first = owners.partition_point(|&r| r < rank);
    let last = owners.partition_point(|&r| r <= rank);
    let lengths = top.subtree_lengths();
    let mut key_start: usize = lengths[..first].iter().sum();
    let mut t = DistributedTree {
        n,
        depth,
        cut,
        subtrees: first..last,
        sub: Vec::new(),
        top_nodes: Vec::new(),
        top_boxes: Vec::new(),
        key: Vec::new(),
        index: Vec::new(),
        x: Vec::new(),
        y: Vec::new(),
        z: Vec::new(),
        m: Vec::new(),
        h: Vec::new(),
    };
    let mut at = 0usize;
    let theta = solver.opening_angle;
    for (s, &len) in lengths.iter().enumerate().take(last).skip(first) {
        let part = mine.get(at..at + len).ok_or_else(|| {
            comm_error(format!(
                "gravity tree on rank {rank}: subtree {s} arrived incomplete"
            ))
        })?;
        if part.iter().any(|c| c[1] as usize != s) {
            return Err(comm_error(format!(
                "gravity tree on rank {rank}: subtree {s} arrived mixed with another"
            )));
        }
        if len == 0 {
            return Err(Error::InvalidParameter {
                name: "group_size".into(),
                message: format!(
                    "{}: subtree {s} of the distributed gravity tree holds no particle",
                    solver.group_size
                ),
            });
        }
        let pos: Vec<Vec3> = part.iter().map(|c| [c[2], c[3], c[4]]).collect();
        let tree = Tree::build_with_depth(&pos, depth - cut)?;
        let offset = t.key.len();
        let (mut m, mut h) = (Vec::with_capacity(len), Vec::with_capacity(len));
        for (i, &o) in tree.order().iter().enumerate() {
            let c = &part[o as usize];
            t.key.push((key_start + i) as u32);
            t.index.push(c[0] as u32);
            t.x.push(c[2]);
            t.y.push(c[3]);
            t.z.push(c[4]);
            m.push(c[5]);
            h.push(c[6]);
        }
        let mut nodes = Vec::new();
        moments(&tree, &m, &h, theta, &mut nodes);
        t.m.extend(m);
        t.h.extend(h);
        t.sub.push(Subtree {
            number: s,
            tree,
            key_start,
            offset,
            nodes,
        });
        key_start += len;
        at += len;
    }
    if at != mine.len() {
        return Err(comm_error(format!(
            "gravity tree on rank {rank}: received particles of subtrees it does not own"
        )));
    }

    // The subtree roots to every rank; the top combined from them.
    let roots: Vec<RootRecord> = t
        .sub
        .iter()
        .map(|s| node_to_record(s.number, &s.nodes[0], &s.tree.node_bounds(0)))
        .collect();
    let received = sender.all_to_all(comm, vec![roots; comm.size()])?;
    let count = 1usize << cut;
    let first_sub = count - 1;
    t.top_nodes = vec![Node::default(); 2 * count - 1];
    t.top_boxes = vec![Aabb::EMPTY; 2 * count - 1];
    let mut seen = vec![false; count];
    for r in received.iter().flatten() {
        let s = r[0] as usize;
        if s >= count || seen[s] {
            return Err(comm_error(format!(
                "gravity tree on rank {rank}: subtree root {} received twice or out of range",
                r[0]
            )));
        }
        seen[s] = true;
        let (node, b) = record_to_node(r);
        t.top_nodes[first_sub + s] = node;
        t.top_boxes[first_sub + s] = b;
    }
    if seen.iter().any(|&x| !x) {
        return Err(comm_error(format!(
            "gravity tree on rank {rank}: a subtree root is missing"
        )));
    }
    for k in (0..first_sub).rev() {
        let mut node = parent_moments(&t.top_nodes[2 * k + 1], &t.top_nodes[2 * k + 2]);
        let b = top
            .node(k)
            .ok_or_else(|| comm_error(format!("gravity tree: top node {k} missing")))?
            .bounds;
        node.open2 = open2(&node, &b, theta);
        t.top_nodes[k] = node;
        t.top_boxes[k] = b;
    }
    Ok(t)
}

#[cfg(test)]
mod tests {
    use super::super::barnes_hut::moments;
    use super::*;
    use crate::comm::run_ranks;
    use crate::kernel::M4;
    use crate::particles::Particles;

    fn strided(p: &Particles, r: usize, k: usize) -> (Vec<Vec3>, Vec<f64>, Vec<f64>, Vec<u32>) {
        let mut out = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for i in (r..p.len()).step_by(k) {
            out.0.push(p.position[i]);
            out.1.push(p.mass[i]);
            out.2.push(p.smoothing_length[i]);
            out.3.push(i as u32);
        }
        out
    }

    pub(super) fn clumps(n: usize) -> Particles {
        crate::setup::clustered::clumps(
            n,
            Aabb {
                lo: [-1.0; 3],
                hi: [1.0; 3],
            },
            7,
        )
        .unwrap()
    }

    #[test]
    fn every_node_has_the_serial_moments_on_one_to_four_ranks() {
        let p = clumps(3000);
        let solver = BarnesHut::new(M4, 1.0, 0.5);
        let tree = Tree::build_with_leaf_size(&p.position, solver.leaf_size).unwrap();
        let m = tree.to_tree_order(&p.mass);
        let h = tree.to_tree_order(&p.smoothing_length);
        let mut serial = Vec::new();
        moments(&tree, &m, &h, solver.opening_angle, &mut serial);
        for k in 1..=4 {
            let checked = run_ranks(k, |comm| {
                let (x, m, h, i) = strided(&p, comm.rank(), k);
                let mut sender = Sender::default();
                let t = build_tree(&solver, &comm, &mut sender, &x, &m, &h, &i).unwrap();
                assert_eq!(t.depth, tree.depth());
                for (j, (node, b)) in t.top_nodes.iter().zip(&t.top_boxes).enumerate() {
                    assert_eq!(*node, serial[j], "top node {j} on {k} ranks");
                    assert_eq!(*b, tree.node_bounds(j), "top box {j}");
                }
                let mut count = 0;
                for s in &t.sub {
                    for (j, node) in s.nodes.iter().enumerate() {
                        let g = t.global_index(s.number, j);
                        assert_eq!(t.local_index(g), (s.number, j));
                        assert_eq!(*node, serial[g], "node {g} on {k} ranks");
                        assert_eq!(t.node(g).unwrap().1, tree.node_bounds(g));
                        count += 1;
                    }
                    for (i, &key) in t.key[s.offset..s.offset + s.tree.len()].iter().enumerate() {
                        assert_eq!(tree.order()[key as usize], t.index[s.offset + i]);
                    }
                }
                count
            })
            .unwrap();
            // Every node below the cut is held by exactly one rank.
            let cut = ceil_log2(SUBTREES_PER_RANK * k).min(group_depth(3000, tree.depth(), 64));
            assert_eq!(
                checked.iter().sum::<usize>(),
                serial.len() + 1 - (1usize << cut)
            );
        }
    }
}
