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
//! # The local essential tree
//! Each rank needs of the others only what the walks of its own groups reach (the "locally
//! essential tree" of Salmon & Warren 1994, J. Comput. Phys. 111, 136). Every rank publishes
//! boxes of its target groups: its nodes of the smallest depth (not above the cut, not below the
//! groups) holding at most [`PUBLISHED_BOX_PARTICLES`] particles, each with its box and largest
//! h. A group inside such a box P, with h no larger, is at least as far from any node box and any
//! centre of mass as P, so it takes a node as a multipole cell whenever P does under the serial
//! criterion (separated by the softened reach and beyond (b_max/θ)², module docs of
//! `barnes_hut`). Each rank walks its own subtrees for each other rank: a node taken whole by
//! every published box of that rank is not opened; otherwise its children are sent (heap index,
//! moments, box, key range), and at a leaf its particles (key, position, mass, h). Every node a
//! serial walk of the receiver's groups visits, and every leaf it opens, then arrives.
//!
//! # The walk
//! Each rank runs the serial group walk for its own groups over the top, own and remote nodes,
//! with the sources (remote particles below the own keys, the own ones, the remote ones above)
//! in key order: every list holds the serial cells and the serial particles in the serial order
//! (ranges of adjacent leaves joined where their keys are adjacent, as in the serial walk),
//! with the serial group box, h, root-box diagonal and global mass ratio, so every target's sums
//! run over the same terms in the same order. The momentum correction sums per node of the sum
//! depth (at or below the cut, so each node on one rank) and adds the partials of all ranks in
//! node order, as the serial code does.
//!
//! Memory per rank: its own particles, the top of the tree (`2^(c+1)` nodes), and its local
//! essential tree (reported in [`DistributedGravityStats`]).
//!
//! Dependencies: [`comm`](crate::comm), [`collective_tree`](crate::collective_tree),
//! [`tree`](crate::tree), [`super::barnes_hut`].

use std::cell::Cell;
use std::collections::HashMap;
use std::ops::Range;

use rayon::prelude::*;

use super::barnes_hut::{
    check_opening_angle, evaluate, fold_sums, group_depth, moments, open2, parent_moments,
    restore_momenta, sum_depth, BarnesHut, Group, MomentumSums, Node, PartialSums, Scratch,
};
use super::interact::Sources;
use super::softening::Softening;
use super::{check_constant, check_inputs, Pool};
use crate::collective_tree::{equal_count_owners, tree_depth, TopTree};
use crate::comm::{Communicator, Plain};
use crate::error::{check_lengths, Error, Result};
use crate::math::norm;
use crate::math::{Aabb, Vec3};
use crate::tree::Tree;
use crate::tree::TreeRange;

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
    pub(super) bytes_sent: Cell<u64>,
}

impl Sender {
    /// An all-to-all of `comm`, its bytes to other ranks counted.
    pub(super) fn all_to_all<C: Communicator, T: Plain>(
        &self,
        comm: &C,
        send: Vec<Vec<T>>,
    ) -> Result<Vec<Vec<T>>> {
        let rank = comm.rank();
        let bytes = send
            .iter()
            .enumerate()
            .filter(|&(r, _)| r != rank)
            .map(|(_, v)| (v.len() * std::mem::size_of::<T>()) as u64)
            .sum::<u64>();
        self.bytes_sent.set(self.bytes_sent.get() + bytes);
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
    /// Key of the first particle of every subtree (`2^c + 1` entries, the last N).
    pub(super) subtree_start: Vec<usize>,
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
    #[cfg(test)]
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
    sender: &Sender,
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
        subtree_start: std::iter::once(0)
            .chain(lengths.iter().scan(0usize, |a, &l| {
                *a += l;
                Some(*a)
            }))
            .collect(),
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

/// A published box of target groups: lo, hi, largest h inside.
type TargetBox = [f64; 7];

/// Record of a node sent to another rank: heap index, 13 moments, 6 box bounds, its keys
/// `a..b` (as [`RootRecord`] after the index, then the key range).
type NodeRecord = [f64; 22];

/// Record of a particle sent to another rank: key, x, y, z, m, h.
type ParticleRecord = [f64; 6];

/// Own particles per published target box, at most: the boxes are those of the own nodes of the
/// smallest depth (not above the cut, not below the groups) holding at most this many.
const PUBLISHED_BOX_PARTICLES: usize = 1024;

/// A node of another rank as this rank received it.
#[derive(Clone, Copy, Debug)]
pub(super) struct RemoteNode {
    pub(super) node: Node,
    pub(super) bounds: Aabb,
    /// Keys of its particles.
    pub(super) keys: (u32, u32),
}

/// The local essential tree of a rank (Salmon & Warren 1994, J. Comput. Phys. 111, 136): the
/// nodes and particles of the other ranks that the walks of its groups reach.
#[derive(Default)]
pub(super) struct EssentialTree {
    /// Remote nodes by heap index in the whole tree.
    pub(super) nodes: HashMap<usize, RemoteNode>,
    /// Remote particles, by key.
    pub(super) particles: Vec<ParticleRecord>,
}

/// Whether every target group inside box `b` (largest h `h_max`) takes `node` (box `nb`) as a
/// multipole cell: the serial criterion on the box. A group inside `b` is at least as far from
/// `nb` and from the centre of mass, with h no larger, so it accepts the cell whenever `b` does.
fn box_accepts(b: &TargetBox, support: f64, node: &Node, nb: &Aabb) -> bool {
    let g = Aabb {
        lo: [b[0], b[1], b[2]],
        hi: [b[3], b[4], b[5]],
    };
    let soft = (support * b[6]).max(support * node.h_max);
    g.distance2_to_box(nb) > soft * soft && g.distance2_to_point(&node.com) > node.open2
}

impl DistributedTree {
    /// The depth of the published target boxes.
    fn publish_depth(&self, group_depth: u32) -> u32 {
        super::barnes_hut::group_depth(self.n, self.depth, PUBLISHED_BOX_PARTICLES)
            .max(self.cut)
            .min(group_depth)
    }

    /// The published boxes of this rank's target groups.
    fn target_boxes(&self, group_depth: u32) -> Vec<TargetBox> {
        let dl = self.publish_depth(group_depth) - self.cut;
        let mut out = Vec::new();
        for sub in &self.sub {
            for j in (1usize << dl) - 1..(1usize << (dl + 1)) - 1 {
                let b = sub.tree.node_bounds(j);
                out.push([
                    b.lo[0],
                    b.lo[1],
                    b.lo[2],
                    b.hi[0],
                    b.hi[1],
                    b.hi[2],
                    sub.nodes[j].h_max,
                ]);
            }
        }
        out
    }

    /// Keys of node `j` of own subtree `sub`.
    fn keys(sub: &Subtree, j: usize) -> (u32, u32) {
        let (a, b) = sub.tree.node_range(j);
        let k = sub.key_start as u32;
        (k + a, k + b)
    }

    /// What the walks of the groups inside `boxes` (another rank's) need of the own subtrees:
    /// every node they may visit below the subtree roots (the roots are on every rank), and the
    /// particles of every leaf they may open.
    fn essential_for(
        &self,
        boxes: &[TargetBox],
        support: f64,
        nodes: &mut Vec<NodeRecord>,
        particles: &mut Vec<ParticleRecord>,
    ) {
        let mut stack = Vec::new();
        for sub in &self.sub {
            let first_leaf = sub.tree.leaf_count() - 1;
            stack.clear();
            stack.push(0usize);
            while let Some(j) = stack.pop() {
                let node = &sub.nodes[j];
                let nb = sub.tree.node_bounds(j);
                if boxes.iter().all(|b| box_accepts(b, support, node, &nb)) {
                    continue;
                }
                if j >= first_leaf {
                    let (a, b) = sub.tree.leaf_range(j - first_leaf);
                    for t in a as usize..b as usize {
                        let i = sub.offset + t;
                        particles.push([
                            f64::from(self.key[i]),
                            self.x[i],
                            self.y[i],
                            self.z[i],
                            self.m[i],
                            self.h[i],
                        ]);
                    }
                } else {
                    for c in [2 * j + 1, 2 * j + 2] {
                        let r = node_to_record(0, &sub.nodes[c], &sub.tree.node_bounds(c));
                        let (a, b) = Self::keys(sub, c);
                        let mut rec = [0.0; 22];
                        rec[0] = self.global_index(sub.number, c) as f64;
                        rec[1..20].copy_from_slice(&r[1..20]);
                        rec[20] = f64::from(a);
                        rec[21] = f64::from(b);
                        nodes.push(rec);
                        stack.push(c);
                    }
                }
            }
        }
    }
}

/// Exchanges the local essential trees (module docs): every rank publishes the boxes of its
/// target groups and receives from every other rank what its walks need. Collective.
pub(super) fn essential_tree<C: Communicator>(
    comm: &C,
    sender: &Sender,
    tree: &DistributedTree,
    group_depth: u32,
    support: f64,
) -> Result<EssentialTree> {
    let rank = comm.rank();
    let boxes = tree.target_boxes(group_depth);
    let send: Vec<Vec<TargetBox>> = (0..comm.size())
        .map(|r| if r == rank { Vec::new() } else { boxes.clone() })
        .collect();
    let published = sender.all_to_all(comm, send)?;
    let mut node_send = Vec::with_capacity(comm.size());
    let mut particle_send = Vec::with_capacity(comm.size());
    for (r, b) in published.iter().enumerate() {
        let (mut nodes, mut particles) = (Vec::new(), Vec::new());
        if r != rank {
            tree.essential_for(b, support, &mut nodes, &mut particles);
        }
        node_send.push(nodes);
        particle_send.push(particles);
    }
    let nodes_in = sender.all_to_all(comm, node_send)?;
    let particles_in = sender.all_to_all(comm, particle_send)?;
    let mut out = EssentialTree::default();
    for rec in nodes_in.iter().flatten() {
        let (node, bounds) = record_to_node(&[
            0.0, rec[1], rec[2], rec[3], rec[4], rec[5], rec[6], rec[7], rec[8], rec[9], rec[10],
            rec[11], rec[12], rec[13], rec[14], rec[15], rec[16], rec[17], rec[18], rec[19],
        ]);
        let k = rec[0] as usize;
        if k < tree.top_nodes.len() || out.nodes.contains_key(&k) {
            return Err(comm_error(format!(
                "gravity on rank {rank}: remote node {k} received twice or of the top"
            )));
        }
        out.nodes.insert(
            k,
            RemoteNode {
                node,
                bounds,
                keys: (rec[20] as u32, rec[21] as u32),
            },
        );
    }
    out.particles = particles_in.into_iter().flatten().collect();
    out.particles
        .sort_unstable_by(|a, b| a[0].partial_cmp(&b[0]).unwrap_or(std::cmp::Ordering::Equal));
    if out.particles.windows(2).any(|w| w[0][0] == w[1][0]) {
        return Err(comm_error(format!(
            "gravity on rank {rank}: a remote particle received twice"
        )));
    }
    Ok(out)
}

/// `e` with a local particle index replaced by the original index `index[i]`.
fn by_original_index(e: Error, index: &[u32]) -> Error {
    e.with_particle_index(index)
}

/// A node as the walk sees it.
struct View<'a> {
    node: &'a Node,
    bounds: Aabb,
    keys: (u32, u32),
}

/// The sources of a rank's walk: the remote particles of keys below the own ones, the own
/// particles, the remote ones above, in key order.
struct Combined {
    keys: Vec<u32>,
    x: Vec<f64>,
    y: Vec<f64>,
    z: Vec<f64>,
    m: Vec<f64>,
    h_inv: Vec<f64>,
    /// Index of the first own particle.
    own_at: usize,
    /// The own particles' keys, `own_keys.0..own_keys.1`, when they are consecutive (a rank's
    /// contiguous run of subtrees): their ranges are found without a search.
    own_keys: Option<(u32, u32)>,
}

impl Combined {
    fn new(t: &DistributedTree, e: &EssentialTree) -> Combined {
        let own_first = t.key.first().copied().unwrap_or(0);
        let before = e.particles.partition_point(|p| p[0] < f64::from(own_first));
        let total = t.key.len() + e.particles.len();
        let mut c = Combined {
            keys: Vec::with_capacity(total),
            x: Vec::with_capacity(total),
            y: Vec::with_capacity(total),
            z: Vec::with_capacity(total),
            m: Vec::with_capacity(total),
            h_inv: Vec::with_capacity(total),
            own_at: before,
            own_keys: match (t.key.first(), t.key.last()) {
                (Some(&a), Some(&b)) if (b - a) as usize + 1 == t.key.len() => Some((a, b + 1)),
                _ => None,
            },
        };
        let remote = |c: &mut Combined, p: &ParticleRecord| {
            c.keys.push(p[0] as u32);
            c.x.push(p[1]);
            c.y.push(p[2]);
            c.z.push(p[3]);
            c.m.push(p[4]);
            c.h_inv.push(1.0 / p[5]);
        };
        for p in &e.particles[..before] {
            remote(&mut c, p);
        }
        for i in 0..t.key.len() {
            c.keys.push(t.key[i]);
            c.x.push(t.x[i]);
            c.y.push(t.y[i]);
            c.z.push(t.z[i]);
            c.m.push(t.m[i]);
            c.h_inv.push(1.0 / t.h[i]);
        }
        for p in &e.particles[before..] {
            remote(&mut c, p);
        }
        c
    }

    /// The indices here of the particles of keys `a..b`, all present.
    fn range(&self, (a, b): (u32, u32)) -> Option<TreeRange> {
        if let Some((first, end)) = self.own_keys {
            if first <= a && a <= b && b <= end {
                let s = self.own_at + (a - first) as usize;
                return Some((s as u32, (s + (b - a) as usize) as u32));
            }
        }
        let s = self.keys.partition_point(|&k| k < a);
        let e = s + b.checked_sub(a)? as usize;
        if b > a && (self.keys.get(s) != Some(&a) || self.keys.get(e - 1) != Some(&(b - 1))) {
            return None;
        }
        Some((s as u32, e as u32))
    }
}

/// The walk of one rank over the own, top and remote nodes.
struct DistributedWalk<'a, S: Softening> {
    solver: &'a BarnesHut<S>,
    tree: &'a DistributedTree,
    remote: &'a EssentialTree,
    sources: &'a Combined,
    diagonal: f64,
    mass_ratio: f64,
}

impl<S: Softening> DistributedWalk<'_, S> {
    fn view(&self, k: usize) -> Result<View<'_>> {
        let t = self.tree;
        if k < t.top_nodes.len() {
            let first_sub = t.top_nodes.len() / 2;
            let keys = if k >= first_sub {
                let s = k - first_sub;
                (t.subtree_start[s] as u32, t.subtree_start[s + 1] as u32)
            } else {
                (0, 0)
            };
            return Ok(View {
                node: &t.top_nodes[k],
                bounds: t.top_boxes[k],
                keys,
            });
        }
        let (s, j) = t.local_index(k);
        if t.subtrees.contains(&s) {
            let sub = &t.sub[s - t.subtrees.start];
            return Ok(View {
                node: &sub.nodes[j],
                bounds: sub.tree.node_bounds(j),
                keys: DistributedTree::keys(sub, j),
            });
        }
        self.remote
            .nodes
            .get(&k)
            .map(|r| View {
                node: &r.node,
                bounds: r.bounds,
                keys: r.keys,
            })
            .ok_or_else(|| {
                comm_error(format!(
                    "gravity: node {k} is missing from the local essential tree"
                ))
            })
    }

    /// The walk of group `j` of own subtree `sub` (as `Walk::group` of the serial tree code).
    fn group(
        &self,
        sub: &Subtree,
        j: usize,
        sc: &mut Scratch,
        acc: &mut [Vec3],
        pot: &mut [f64],
    ) -> Result<()> {
        let support = self.solver.kernel.support();
        let first_leaf = (1usize << self.tree.depth) - 1;
        let gnode = &sub.nodes[j];
        let group_box: Aabb = sub.tree.node_bounds(j);
        let group_soft = support * gnode.h_max;
        sc.cells.clear();
        sc.far.clear();
        sc.near.clear();
        sc.stack.clear();
        sc.stack.push(0);
        let mut nearest_cell2 = f64::INFINITY;
        let mut h_min = gnode.h_min;
        // Key ends of the last far and near ranges: adjacent leaves join as in the serial walk.
        let (mut far_end, mut near_end) = (u32::MAX, u32::MAX);
        while let Some(k) = sc.stack.pop() {
            let v = self.view(k)?;
            let node = v.node;
            let soft = group_soft.max(support * node.h_max);
            let separated = group_box.distance2_to_box(&v.bounds) > soft * soft;
            let d2 = group_box.distance2_to_point(&node.com);
            if separated && d2 > node.open2 {
                sc.cells.push(node.com, node.mass, &node.quad);
                nearest_cell2 = nearest_cell2.min(d2);
            } else if k >= first_leaf {
                let range = self.sources.range(v.keys).ok_or_else(|| {
                    comm_error(format!(
                        "gravity: particles of leaf {k} are missing from the local essential tree"
                    ))
                })?;
                if !separated {
                    h_min = h_min.min(node.h_min);
                }
                let (list, end) = if separated {
                    (&mut sc.far, &mut far_end)
                } else {
                    (&mut sc.near, &mut near_end)
                };
                match list.last_mut() {
                    Some(last) if *end == v.keys.0 => last.1 = range.1,
                    _ => list.push(range),
                }
                *end = v.keys.1;
            } else {
                sc.stack.push(2 * k + 2);
                sc.stack.push(2 * k + 1);
            }
        }
        let (s, e) = sub.tree.node_range(j);
        let at = self.sources.own_at + sub.offset;
        let src = Sources {
            x: &self.sources.x,
            y: &self.sources.y,
            z: &self.sources.z,
            m: &self.sources.m,
            h_inv: &self.sources.h_inv,
            first_id: 0,
        };
        let group = Group {
            node: gnode,
            bounds: group_box,
            targets: (at + s as usize, at + e as usize),
            h_min,
            nearest_cell2,
        };
        evaluate(
            self.solver,
            &src,
            self.diagonal,
            self.mass_ratio,
            &group,
            sc,
            acc,
            pot,
        );
        Ok(())
    }
}

/// The partial sums of the momentum correction gathered from every rank (each holds those of
/// its subtrees, and the ranks hold consecutive runs of subtrees in rank order).
struct RankSums<'a, C: Communicator> {
    comm: &'a C,
    sender: &'a Sender,
}

impl<C: Communicator> PartialSums for RankSums<'_, C> {
    fn total<const K: usize>(&self, parts: &[[f64; K]]) -> Result<[f64; K]> {
        let all = self
            .sender
            .all_to_all(self.comm, vec![parts.to_vec(); self.comm.size()])?;
        let all: Vec<[f64; K]> = all.into_iter().flatten().collect();
        Ok(fold_sums(&all))
    }
}

/// What one rank holds after [`BarnesHut::compute_distributed`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DistributedGravity {
    /// Original indices of this rank's particles (those of its subtrees, in the serial tree
    /// order).
    pub indices: Vec<u32>,
    /// Their accelerations.
    pub acceleration: Vec<Vec3>,
    /// Their potentials.
    pub potential: Vec<f64>,
    /// What the rank held and sent.
    pub stats: DistributedGravityStats,
}

/// The sizes of one rank's part of a distributed tree-gravity evaluation.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DistributedGravityStats {
    /// Own particles (targets).
    pub own: usize,
    /// Nodes of other ranks received (the local essential tree, without the top of the tree).
    pub remote_nodes: usize,
    /// Particles of other ranks received.
    pub remote_particles: usize,
    /// Bytes sent to other ranks, all exchanges together.
    pub bytes_sent: u64,
}

impl<S: Softening> BarnesHut<S> {
    /// The tree code on particles spread over the ranks of `comm` (module docs of
    /// `gravity::distributed`): each rank passes its share (any split of the whole set, original
    /// indices `indices`) and gets the accelerations and potentials of the particles of its
    /// subtrees, bit for bit those of the serial [`compute`](Self::compute) on the whole set,
    /// for any number of ranks.
    ///
    /// Collective: every rank of `comm` must call it with the same solver.
    ///
    /// # Errors
    /// As [`compute`](Self::compute) (on the rank holding the bad input; the others get
    /// [`Error::InvalidParameter`] naming `particles`); the errors of
    /// [`TopTree::build`]; [`Error::InvalidParameter`] naming `group_size` when a subtree of the
    /// cut is empty; [`Error::Communication`] from `comm` or for inconsistent exchanges.
    pub fn compute_distributed<C: Communicator>(
        &self,
        comm: &C,
        positions: &[Vec3],
        masses: &[f64],
        smoothing_lengths: &[f64],
        indices: &[u32],
    ) -> Result<DistributedGravity> {
        let checked = (|| {
            check_constant(self.gravitational_constant)?;
            check_opening_angle("theta", self.opening_angle)?;
            if self.group_size == 0 {
                return Err(Error::InvalidParameter {
                    name: "group_size".into(),
                    message: "must be at least 1".into(),
                });
            }
            check_lengths(
                positions.len(),
                &[
                    ("masses", masses.len()),
                    ("smoothing_lengths", smoothing_lengths.len()),
                    ("indices", indices.len()),
                ],
            )?;
            // A rank may hold no particle; the whole set may not (`TopTree::build`).
            if positions.is_empty() {
                return Ok(());
            }
            check_inputs(positions, masses, smoothing_lengths)
                .map_err(|e| by_original_index(e, indices))
        })();
        let mut bad = [u64::from(checked.is_err())];
        comm.all_reduce_sum_u64(&mut bad)?;
        checked?;
        if bad[0] > 0 {
            return Err(Error::InvalidParameter {
                name: "particles".into(),
                message: format!("{} rank(s) passed invalid input to the gravity", bad[0]),
            });
        }
        let sender = Sender::default();
        let tree = build_tree(
            self,
            comm,
            &sender,
            positions,
            masses,
            smoothing_lengths,
            indices,
        )?;
        let gd = group_depth(tree.n, tree.depth, self.group_size);
        let support = self.kernel.support();
        let remote = essential_tree(comm, &sender, &tree, gd, support)?;
        let mut extremes = [masses.iter().fold(f64::INFINITY, |a, &m| a.min(m))];
        comm.all_reduce_min_f64(&mut extremes)?;
        let m_min = extremes[0];
        let mut extremes = [masses.iter().fold(0.0f64, |a, &m| a.max(m))];
        comm.all_reduce_max_f64(&mut extremes)?;
        let m_max = extremes[0];
        let sources = Combined::new(&tree, &remote);
        let walk = DistributedWalk {
            solver: self,
            tree: &tree,
            remote: &remote,
            sources: &sources,
            diagonal: norm(&tree.top_boxes[0].extent()),
            mass_ratio: m_max / m_min,
        };

        let own = tree.key.len();
        let mut acc = vec![[0.0; 3]; own];
        let mut pot = vec![0.0; own];
        // The groups, each with its outputs (they cover the own particles in order).
        let dl = gd - tree.cut;
        let mut jobs = Vec::new();
        {
            let (mut a_rest, mut p_rest) = (&mut acc[..], &mut pot[..]);
            for sub in &tree.sub {
                for j in (1usize << dl) - 1..(1usize << (dl + 1)) - 1 {
                    let (s, e) = sub.tree.node_range(j);
                    let len = (e - s) as usize;
                    let (a, ar) = std::mem::take(&mut a_rest).split_at_mut(len);
                    let (p, pr) = std::mem::take(&mut p_rest).split_at_mut(len);
                    a_rest = ar;
                    p_rest = pr;
                    jobs.push((sub, j, a, p));
                }
            }
        }
        let pool: Pool<Scratch> = Pool::default();
        jobs.into_par_iter()
            .map(|(sub, j, a, p)| pool.with(|sc| walk.group(sub, j, sc, a, p)))
            .collect::<Result<Vec<()>>>()?;

        if self.conserve_momentum {
            let sd = sum_depth(gd);
            let sl = sd
                .checked_sub(tree.cut)
                .ok_or_else(|| Error::InvalidParameter {
                    name: "ranks".into(),
                    message: format!(
                        "cut depth {} below the depth {sd} of the momentum sums",
                        tree.cut
                    ),
                })?;
            let mut momentum = MomentumSums::default();
            momentum.ranges = tree
                .sub
                .iter()
                .flat_map(|sub| {
                    ((1usize << sl) - 1..(1usize << (sl + 1)) - 1).map(move |j| {
                        let (a, b) = sub.tree.node_range(j);
                        let o = sub.offset as u32;
                        (a + o, b + o)
                    })
                })
                .collect();
            restore_momenta(
                &tree.x,
                &tree.y,
                &tree.z,
                &tree.m,
                &mut acc,
                &mut momentum,
                &RankSums {
                    comm,
                    sender: &sender,
                },
            )?;
        }
        Ok(DistributedGravity {
            stats: DistributedGravityStats {
                own,
                remote_nodes: remote.nodes.len(),
                remote_particles: remote.particles.len(),
                bytes_sent: sender.bytes_sent.get(),
            },
            indices: tree.index,
            acceleration: acc,
            potential: pot,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::super::barnes_hut::moments;
    use super::*;
    use crate::comm::run_ranks;
    use crate::kernel::Kernel;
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

    /// `p` with the smoothing lengths of 48 neighbours.
    fn with_h(mut p: Particles) -> Particles {
        let tree = Tree::build(&p.position).unwrap();
        p.smoothing_length = crate::smoothing::exact_smoothing_lengths(&tree, 48, 2.0).unwrap();
        p
    }

    pub(super) fn clumps(n: usize) -> Particles {
        with_h(
            crate::setup::clustered::clumps(
                n,
                Aabb {
                    lo: [-1.0; 3],
                    hi: [1.0; 3],
                },
                7,
            )
            .unwrap(),
        )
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
                let sender = Sender::default();
                let t = build_tree(&solver, &comm, &sender, &x, &m, &h, &i).unwrap();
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

    fn polytrope(n: usize) -> Particles {
        with_h(crate::setup::spherical::polytrope_n1(n, 3).unwrap())
    }

    #[test]
    fn the_essential_tree_holds_every_node_and_leaf_the_serial_walk_reaches() {
        let p = clumps(3000);
        for theta in [0.5, 0.35] {
            let solver = BarnesHut::new(M4, 1.0, theta);
            let tree = Tree::build_with_leaf_size(&p.position, solver.leaf_size).unwrap();
            let m = tree.to_tree_order(&p.mass);
            let h = tree.to_tree_order(&p.smoothing_length);
            let mut serial = Vec::new();
            moments(&tree, &m, &h, theta, &mut serial);
            let support = solver.kernel.support();
            let first_leaf = tree.leaf_count() - 1;
            for k in 2..=4 {
                let sizes = run_ranks(k, |comm| {
                    let (x, m, h, i) = strided(&p, comm.rank(), k);
                    let sender = Sender::default();
                    let t = build_tree(&solver, &comm, &sender, &x, &m, &h, &i).unwrap();
                    let gd = group_depth(t.n, t.depth, solver.group_size);
                    let e = essential_tree(&comm, &sender, &t, gd, support).unwrap();
                    let c = Combined::new(&t, &e);
                    let dl = gd - t.cut;
                    let mut groups = 0;
                    for sub in &t.sub {
                        for j in (1usize << dl) - 1..(1usize << (dl + 1)) - 1 {
                            let g = t.global_index(sub.number, j);
                            groups += 1;
                            let gb = tree.node_bounds(g);
                            let gs = support * serial[g].h_max;
                            let mut stack = vec![0usize];
                            while let Some(k) = stack.pop() {
                                let held = k < t.top_nodes.len()
                                    || t.subtrees.contains(&t.local_index(k).0)
                                    || e.nodes.contains_key(&k);
                                assert!(held, "node {k} missing for group {g}");
                                let node = &serial[k];
                                let soft = gs.max(support * node.h_max);
                                let sep = gb.distance2_to_box(&tree.node_bounds(k)) > soft * soft;
                                if sep && gb.distance2_to_point(&node.com) > node.open2 {
                                    continue;
                                }
                                if k >= first_leaf {
                                    let keys = tree.leaf_range(k - first_leaf);
                                    assert!(c.range(keys).is_some(), "leaf {k} for group {g}");
                                } else {
                                    stack.push(2 * k + 2);
                                    stack.push(2 * k + 1);
                                }
                            }
                        }
                    }
                    assert!(groups > 0);
                    (t.key.len(), e.nodes.len(), e.particles.len())
                })
                .unwrap();
                // Each rank receives only part of the other ranks' particles and nodes.
                for (own, nodes, particles) in sizes {
                    eprintln!(
                        "θ = {theta}, N = {}, K = {k}: own {own}, remote nodes {nodes}, \
                         remote particles {particles}",
                        p.len()
                    );
                    assert!(particles < p.len() - own);
                    assert!(nodes < serial.len());
                }
            }
        }
    }

    #[test]
    fn distributed_gravity_has_the_serial_bits_on_one_to_four_ranks() {
        for (name, p) in [("clumps", clumps(2000)), ("polytrope", polytrope(2000))] {
            for theta in [0.5, 0.35] {
                for single in [true, false] {
                    for conserve in [true, false] {
                        let mut solver = BarnesHut::new(M4, 1.0, theta);
                        solver.single_precision = single;
                        solver.conserve_momentum = conserve;
                        let n = p.len();
                        let mut acc = vec![[0.0; 3]; n];
                        let mut pot = vec![0.0; n];
                        solver
                            .compute(
                                &p.position,
                                &p.mass,
                                &p.smoothing_length,
                                &mut acc,
                                &mut pot,
                            )
                            .unwrap();
                        for k in 1..=4 {
                            let out = run_ranks(k, |comm| {
                                let (x, m, h, i) = strided(&p, comm.rank(), k);
                                solver.compute_distributed(&comm, &x, &m, &h, &i).unwrap()
                            })
                            .unwrap();
                            let mut seen = vec![false; n];
                            for (r, d) in out.iter().enumerate() {
                                assert_eq!(d.stats.own, d.indices.len());
                                if conserve && single && theta == 0.5 {
                                    eprintln!(
                                        "{name} N={n} K={k} rank {r}: own {}, remote nodes {}, \
                                         remote particles {}, bytes sent {}",
                                        d.stats.own,
                                        d.stats.remote_nodes,
                                        d.stats.remote_particles,
                                        d.stats.bytes_sent
                                    );
                                }
                                for (t, &i) in d.indices.iter().enumerate() {
                                    let i = i as usize;
                                    assert!(!seen[i]);
                                    seen[i] = true;
                                    let what = format!(
                                        "{name} θ={theta} f32={single} conserve={conserve} \
                                         K={k} particle {i}"
                                    );
                                    for a in 0..3 {
                                        assert_eq!(
                                            d.acceleration[t][a].to_bits(),
                                            acc[i][a].to_bits(),
                                            "{what}"
                                        );
                                    }
                                    assert_eq!(
                                        d.potential[t].to_bits(),
                                        pot[i].to_bits(),
                                        "{what}"
                                    );
                                }
                            }
                            assert!(seen.iter().all(|&s| s));
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn uneven_shares_with_an_empty_rank_have_the_serial_bits() {
        let p = clumps(1500);
        let solver = BarnesHut::new(M4, 1.0, 0.5);
        let n = p.len();
        let mut acc = vec![[0.0; 3]; n];
        let mut pot = vec![0.0; n];
        solver
            .compute(
                &p.position,
                &p.mass,
                &p.smoothing_length,
                &mut acc,
                &mut pot,
            )
            .unwrap();
        // Rank 0 holds everything, rank 1 nothing, rank 2 nothing.
        let out = run_ranks(3, |comm| {
            let (x, m, h, i) = if comm.rank() == 0 {
                strided(&p, 0, 1)
            } else {
                Default::default()
            };
            solver.compute_distributed(&comm, &x, &m, &h, &i).unwrap()
        })
        .unwrap();
        assert_eq!(out.iter().map(|d| d.indices.len()).sum::<usize>(), n);
        for d in &out {
            assert!(
                d.stats.own > 0,
                "every rank owns subtrees after the exchange"
            );
            for (t, &i) in d.indices.iter().enumerate() {
                let i = i as usize;
                assert_eq!(
                    d.acceleration[t].map(f64::to_bits),
                    acc[i].map(f64::to_bits)
                );
                assert_eq!(d.potential[t].to_bits(), pot[i].to_bits());
            }
        }
    }

    #[test]
    fn bad_input_is_an_error_on_every_rank_naming_the_original_index() {
        let p = clumps(800);
        let solver = BarnesHut::new(M4, 1.0, 0.5);
        let out = run_ranks(2, |comm| {
            let (x, mut m, h, i) = strided(&p, comm.rank(), 2);
            if comm.rank() == 1 {
                m[3] = -1.0;
            }
            solver.compute_distributed(&comm, &x, &m, &h, &i)
        })
        .unwrap();
        match &out[1] {
            Err(Error::InvalidParticle { index, field, .. }) => {
                assert_eq!(*index, 7, "original index of the 4th particle of rank 1");
                assert_eq!(*field, "m");
            }
            other => panic!("rank 1: {other:?}"),
        }
        match &out[0] {
            Err(Error::InvalidParameter { name, .. }) => assert_eq!(name, "particles"),
            other => panic!("rank 0: {other:?}"),
        }
    }

    #[test]
    fn cut_at_the_leaves_and_other_sizes_have_the_serial_bits() {
        // N = 100, leaves of 4, groups of 4: the cut falls on the leaves (depth 5) for 2-4
        // ranks; leaves of 2 and groups of 16 on 700 particles cut above the groups.
        for (n, leaf, group) in [(100, 4, 4), (700, 2, 16)] {
            let p = polytrope(n);
            let mut solver = BarnesHut::new(M4, 1.0, 0.35);
            solver.leaf_size = leaf;
            solver.group_size = group;
            let mut acc = vec![[0.0; 3]; n];
            let mut pot = vec![0.0; n];
            solver
                .compute(
                    &p.position,
                    &p.mass,
                    &p.smoothing_length,
                    &mut acc,
                    &mut pot,
                )
                .unwrap();
            for k in 1..=4 {
                let out = run_ranks(k, |comm| {
                    let (x, m, h, i) = strided(&p, comm.rank(), k);
                    solver.compute_distributed(&comm, &x, &m, &h, &i).unwrap()
                })
                .unwrap();
                assert_eq!(out.iter().map(|d| d.indices.len()).sum::<usize>(), n);
                for d in &out {
                    for (t, &i) in d.indices.iter().enumerate() {
                        let i = i as usize;
                        let what = format!("N = {n}, K = {k}, particle {i}");
                        assert_eq!(
                            d.acceleration[t].map(f64::to_bits),
                            acc[i].map(f64::to_bits),
                            "{what}"
                        );
                        assert_eq!(d.potential[t].to_bits(), pot[i].to_bits(), "{what}");
                    }
                }
            }
        }
    }
}
