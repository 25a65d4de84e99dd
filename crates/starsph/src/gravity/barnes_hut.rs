//! [`BarnesHut`]: a tree code (Barnes & Hut 1986, Nature 324, 446) on the balanced k-d tree of
//! [`crate::tree`], with monopole and quadrupole moments and a group walk.
//!
//! # Moments
//! Every node stores its mass M, centre of mass c, traceless quadrupole Q_ab = Σ m (3 d_a d_b −
//! d² δ_ab) (d = x − c), and the largest h inside it. Leaves sum their particles; a parent adds its
//! children's Q shifted to its own centre (parallel-axis theorem: Q += M_child (3 s_a s_b − s² δ_ab),
//! s = c_child − c), level by level from the leaves up.
//!
//! # Opening criterion
//! The targets are walked in groups: the nodes of the depth where a node holds at most
//! [`BarnesHut::group_size`] particles. For a group with box G, a node with box B, centre of mass c
//! and b_max = the distance from c to the farthest corner of B (≥ the distance from c to any of its
//! particles) is used as a multipole cell when both
//!
//! 1. dist(c, G) > b_max/θ (the "b_max" criterion of Salmon & Warren 1994, J. Comput. Phys. 111,
//!    136, and Barnes 1994, whose multipole error bound grows with b_max/d; here for every target
//!    of the group, not only its centre), and
//! 2. dist(G, B) > 2 max(h_max(G), h_max(B)) (every pair between them is beyond both supports, so
//!    their interaction is exactly Newtonian and the multipole expansion of 1/r applies; a target
//!    inside a node's box grown by the node's largest 2h therefore always opens it).
//!
//! θ is thus b_max/d, not the classical l/d (l the longest edge of B): for a cube with c at its
//! centre b_max = 0.87 l, for the 2:1:1 boxes of the k-d tree ~0.6 l, so a given θ opens fewer
//! cells than the classical criterion (earlier versions used dist(c, G) > l/θ + δ, δ = |c − centre
//! of B|). Measured on the n = 1 polytrope (docs/PERFORMANCE.md): θ = 0.5 here gives an rms
//! force error of ~4·10⁻⁴, as l/θ + δ does at θ ≈ 0.7. For an rms error ≤ 1.5·10⁻⁴ (the
//! default leaf and group sizes, N_N = 48; `starsph bench gravity`, errors on random samples of
//! the direct sum): θ = 0.34 at N = 10⁵ (1.41·10⁻⁴; θ = 0.35 gives 1.52·10⁻⁴); at N = 10⁶,
//! θ = 0.34 gives 9.3·10⁻⁵ and θ = 0.4 gives 1.6·10⁻⁴. Groups of 128 reach it at θ = 0.36 for
//! about the same cost, groups of 32 at θ = 0.32 for more.
//!
//! Otherwise the node is opened; an opened leaf contributes its particles one by one, as plain
//! Newtonian point masses when condition 2 holds, and as softened symmetrised pairs otherwise.
//! This yields, per group, three interaction lists (cells, far particles, near particles),
//! evaluated by the loops of [`super::interact`] (the inner loop over the group's targets).
//!
//! # Momentum
//! A tree code's forces are not mutual: the pull of a cell on a group and the pull of the group's
//! particles on the cell's particles are different approximations (different cells, each with
//! its own truncation error), so Σ m a and Σ m x × a are not zero, and a run drifts in linear and
//! angular momentum. On two n = 1 polytropes of 2000 particles 3 R apart (a collision's
//! start), |Σ m a| / Σ m|a| is 2.4·10⁻⁵ at θ = 0.5 and 5·10⁻⁶ at θ = 0.25, the net torque
//! 7·10⁻⁵ and 4·10⁻⁵ (M = R = G = 1), the same in f64 as in f32, while θ = 0 (everything near
//! field, f32) leaves 2·10⁻⁹: the far field's truncation error, not the f32 rounding, is the
//! cause, and it falls only slowly with θ. With [`BarnesHut::conserve_momentum`] (the default)
//! the walk's result is corrected by the smallest change δa (in Σ m |δa|²/|a|) that makes both
//! sums vanish: δa_i = |a_i| (λ + μ × (x_i − c)), three numbers for the force and three for the
//! torque, from two O(N) sums after the walk (see `restore_momenta`). The change is a relative
//! ~10⁻⁵ of each acceleration, well below the walk's own rms error (~3·10⁻⁴ at θ = 0.5), and
//! costs two passes over the particles (≲ 1 % of the walk).
//!
//! # Determinism
//! The tree depends only on the positions; each group's lists are built in a fixed depth-first
//! order and each target's sums run over them in that order; a group writes only its own targets.
//! The two sums of the momentum correction run per node of depth min(tree depth, 15), each over
//! its particles in tree order, the node partials added in node order (so that ranks holding
//! whole subtrees above that depth reproduce them). The result is therefore bit-identical for
//! any number of threads.

use super::interact::{
    cells, cells_f32, far, near, near_f32, near_f32_fits, Cells, F32Scratch, Sources, Sums,
    Targets, F32_RANGE,
};
use super::softening::Softening;
use super::{check_constant, check_inputs, GravitySolver, GravityWorkspace, Pool};
use crate::error::{check_lengths, Error, Result};
use crate::kernel::M4;
use crate::math::{norm, norm2};
use crate::math::{Aabb, Vec3};
use crate::tree::{Tree, TreeRange};
use rayon::prelude::*;
use std::time::Instant;

/// Default opening angle θ.
pub const DEFAULT_OPENING_ANGLE: f64 = 0.5;

/// The opening angles accepted are 0 ≤ θ < `MAX_OPENING_ANGLE`: at θ ≥ 1.5 a cell is taken whole
/// even when the target sits next to its edge, and the multipole expansion no longer converges
/// there. The same bound holds for `[gravity] theta` and every `--theta`.
pub const MAX_OPENING_ANGLE: f64 = 1.5;

/// Checks an opening angle against [0, [`MAX_OPENING_ANGLE`]); the error names `name` (the key or
/// flag the user set).
pub fn check_opening_angle(name: &str, theta: f64) -> Result<()> {
    if theta.is_finite() && (0.0..MAX_OPENING_ANGLE).contains(&theta) {
        Ok(())
    } else {
        Err(Error::InvalidParameter {
            name: name.into(),
            message: format!("opening angle must be in [0, {MAX_OPENING_ANGLE}), got {theta}"),
        })
    }
}

/// Default maximum number of particles in a leaf of the gravity tree (measured: `docs/PERFORMANCE.md`).
pub const DEFAULT_GRAVITY_LEAF_SIZE: usize = 4;

/// Default maximum number of targets in a group (measured: `docs/PERFORMANCE.md`).
pub const DEFAULT_GROUP_SIZE: usize = 64;

/// The tree code. Fields are public so that a caller can set what it needs.
#[derive(Clone, Copy, Debug)]
pub struct BarnesHut<S: Softening = M4> {
    /// The kernel whose mass distribution softens gravity.
    pub kernel: S,
    /// G (code units: 1).
    pub gravitational_constant: f64,
    /// Opening angle θ (≥ 0; 0 opens every node, giving the direct sum).
    pub opening_angle: f64,
    /// Maximum particles per leaf.
    pub leaf_size: usize,
    /// Maximum targets per group of the walk.
    pub group_size: usize,
    /// Evaluate multipole cells and softened near pairs in f32 on scaled coordinates, with f64
    /// sums every 64 sources (the default; ~10⁻⁷ relative rounding, far below the truncation
    /// error at θ ≳ 0.1, and about twice as fast). Off: every interaction in f64 (with θ = 0 the
    /// result then equals [`super::DirectSum`] to round-off).
    pub single_precision: bool,
    /// Remove the net force and the net torque of the walk's truncation errors (the default; see
    /// "Momentum" in the module docs): then Σ m a = 0 and Σ m x × a = 0 to round-off, as for the
    /// direct sum, so that gravity conserves linear and angular momentum exactly. Off: the walk's
    /// accelerations as they come.
    pub conserve_momentum: bool,
}

impl Default for BarnesHut<M4> {
    fn default() -> Self {
        BarnesHut::new(M4, 1.0, DEFAULT_OPENING_ANGLE)
    }
}

/// What one tree-gravity evaluation did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TreeGravityStats {
    /// Seconds for the tree and its moments.
    pub build_seconds: f64,
    /// Seconds for the walks and interactions (including the reordering of the results).
    pub walk_seconds: f64,
    /// Target–cell interactions.
    pub cell_interactions: u64,
    /// Target–particle interactions, Newtonian.
    pub far_interactions: u64,
    /// Target–particle interactions of the near field (within reach of a kernel support of the
    /// group).
    pub near_interactions: u64,
    /// Of those, the pairs evaluated with the softened formula (whole lanes of 16 targets where
    /// any pair of the lane may be softened; the rest of the near field is evaluated as plain
    /// Newtonian pairs).
    pub softened_interactions: u64,
}

impl TreeGravityStats {
    /// Build plus walk.
    pub fn total_seconds(&self) -> f64 {
        self.build_seconds + self.walk_seconds
    }
}

/// The moments of one node of the gravity tree.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(super) struct Node {
    pub(super) mass: f64,
    pub(super) com: Vec3,
    pub(super) quad: [f64; 6],
    pub(super) h_max: f64,
    pub(super) h_min: f64,
    /// (b_max/θ)², the squared distance from the centre of mass beyond which a target may use it.
    pub(super) open2: f64,
}

impl<S: Softening> BarnesHut<S> {
    /// A tree code with `kernel` softening, G = `gravitational_constant` and opening angle
    /// `opening_angle`, default leaf and group sizes.
    pub fn new(kernel: S, gravitational_constant: f64, opening_angle: f64) -> Self {
        BarnesHut {
            kernel,
            gravitational_constant,
            opening_angle,
            leaf_size: DEFAULT_GRAVITY_LEAF_SIZE,
            group_size: DEFAULT_GROUP_SIZE,
            single_precision: true,
            conserve_momentum: true,
        }
    }

    /// As [`GravitySolver::accelerations`], returning the timings and interaction counts. Uses a
    /// fresh workspace: [`compute_in`](Self::compute_in) with one kept across calls allocates less.
    pub fn compute(
        &self,
        positions: &[Vec3],
        masses: &[f64],
        smoothing_lengths: &[f64],
        acceleration: &mut [Vec3],
        potential: &mut [f64],
    ) -> Result<TreeGravityStats> {
        self.compute_in(
            &mut GravityWorkspace::default(),
            positions,
            masses,
            smoothing_lengths,
            acceleration,
            potential,
        )
    }

    /// [`compute`](Self::compute) with the buffers of `workspace` (kept by the caller across
    /// calls; any earlier content is overwritten, the result does not depend on it). After a first
    /// call with as many particles, a call allocates nothing proportional to N but the tree
    /// itself (see [`GravityWorkspace`]).
    pub fn compute_in(
        &self,
        workspace: &mut GravityWorkspace,
        positions: &[Vec3],
        masses: &[f64],
        smoothing_lengths: &[f64],
        acceleration: &mut [Vec3],
        potential: &mut [f64],
    ) -> Result<TreeGravityStats> {
        check_constant(self.gravitational_constant)?;
        let theta = self.opening_angle;
        check_opening_angle("theta", theta)?;
        if self.group_size == 0 {
            return Err(Error::InvalidParameter {
                name: "group_size".into(),
                message: "must be at least 1".into(),
            });
        }
        check_inputs(positions, masses, smoothing_lengths)?;
        let n = positions.len();
        check_lengths(
            n,
            &[
                ("acceleration", acceleration.len()),
                ("potential", potential.len()),
            ],
        )?;
        let mut stats = TreeGravityStats::default();

        let t0 = Instant::now();
        let ws = &mut workspace.tree;
        // The tree kept from the last call is rebuilt in its own buffers (the same tree as a
        // fresh build, bit for bit); the first call builds it.
        let tree = match ws.tree.take() {
            Some(mut t) => {
                t.rebuild_with_leaf_size(positions, self.leaf_size)?;
                t
            }
            None => Tree::build_with_leaf_size(positions, self.leaf_size)?,
        };
        let tree: &Tree = ws.tree.insert(tree);
        gather(tree.order(), masses, &mut ws.m);
        gather(tree.order(), smoothing_lengths, &mut ws.h);
        ws.h_inv.clear();
        ws.h_inv.par_extend(ws.h.par_iter().map(|&h| 1.0 / h));
        moments(tree, &ws.m, &ws.h, theta, &mut ws.nodes);
        let (m, h_inv, nodes) = (&ws.m, &ws.h_inv, &ws.nodes);
        stats.build_seconds = t0.elapsed().as_secs_f64();

        let t1 = Instant::now();
        let (x, y, z) = tree.coordinates();
        let sources = Sources {
            x,
            y,
            z,
            m,
            h_inv,
            first_id: 0,
        };
        let group_depth = group_depth(n, tree.depth(), self.group_size);
        let first_group = (1usize << group_depth) - 1;
        let groups = 1usize << group_depth;
        let (m_min, m_max) = masses
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(a, b), &m| (a.min(m), b.max(m)));
        let e = tree.bounds().extent();
        let diagonal = norm(&e);
        let walk = Walk {
            solver: self,
            tree,
            nodes,
            scratch: &ws.scratch,
            sources: &sources,
            support: self.kernel.support(),
            diagonal,
            mass_ratio: m_max / m_min,
        };
        // Every target belongs to one group, which writes it: the zeros are overwritten.
        ws.acc.clear();
        ws.acc.resize(n, [0.0; 3]);
        ws.pot.clear();
        ws.pot.resize(n, 0.0);
        let counts = walk.groups(first_group, first_group + groups, &mut ws.acc, &mut ws.pot);
        if self.conserve_momentum {
            sum_ranges(tree, group_depth, &mut ws.momentum.ranges);
            restore_momenta(x, y, z, m, &mut ws.acc, &mut ws.momentum, &LocalSums)?;
        }
        tree.scatter_to_original(&ws.acc, acceleration);
        tree.scatter_to_original(&ws.pot, potential);
        stats.walk_seconds = t1.elapsed().as_secs_f64();
        stats.cell_interactions = counts[0];
        stats.far_interactions = counts[1];
        stats.near_interactions = counts[2];
        stats.softened_interactions = counts[3];
        Ok(stats)
    }
}

impl<S: Softening> GravitySolver for BarnesHut<S> {
    fn accelerations(
        &self,
        positions: &[Vec3],
        masses: &[f64],
        smoothing_lengths: &[f64],
        acceleration: &mut [Vec3],
        potential: &mut [f64],
    ) -> Result<()> {
        self.compute(
            positions,
            masses,
            smoothing_lengths,
            acceleration,
            potential,
        )
        .map(|_| ())
    }

    fn accelerations_in(
        &self,
        workspace: &mut GravityWorkspace,
        positions: &[Vec3],
        masses: &[f64],
        smoothing_lengths: &[f64],
        acceleration: &mut [Vec3],
        potential: &mut [f64],
    ) -> Result<()> {
        self.compute_in(
            workspace,
            positions,
            masses,
            smoothing_lengths,
            acceleration,
            potential,
        )
        .map(|_| ())
    }
}

/// The tree code's buffers in a [`GravityWorkspace`]: the tree, tree-order masses, h and 1/h, the
/// node moments, the outputs in tree order, and the per-task scratch of the walk.
#[derive(Default)]
pub(super) struct TreeBuffers {
    tree: Option<Tree>,
    m: Vec<f64>,
    h: Vec<f64>,
    h_inv: Vec<f64>,
    nodes: Vec<Node>,
    acc: Vec<Vec3>,
    pot: Vec<f64>,
    scratch: Pool<Scratch>,
    momentum: MomentumSums,
}

impl TreeBuffers {
    /// Particles of the last call (0 before the first).
    pub(super) fn len(&self) -> usize {
        self.m.len()
    }

    /// Addresses of the N-sized buffers and the number of pooled scratches (tests).
    #[cfg(test)]
    pub(super) fn addresses(&self) -> ([usize; 6], usize) {
        (
            [
                self.m.as_ptr() as usize,
                self.h.as_ptr() as usize,
                self.h_inv.as_ptr() as usize,
                self.nodes.as_ptr() as usize,
                self.acc.as_ptr() as usize,
                self.pot.as_ptr() as usize,
            ],
            self.scratch.len(),
        )
    }
}

/// `out[t] = values[order[t]]` (the permutation into tree order of [`Tree::to_tree_order`]),
/// reusing `out`'s allocation.
fn gather(order: &[u32], values: &[f64], out: &mut Vec<f64>) {
    out.clear();
    out.par_extend(order.par_iter().map(|&o| values[o as usize]));
}

/// The depth of the walk's groups in a gravity tree of `n` particles and depth `depth`: the
/// smallest where a node holds at most `group_size` particles (or the leaves).
pub(super) fn group_depth(n: usize, depth: u32, group_size: usize) -> u32 {
    let mut d = 0u32;
    while d < depth && n.div_ceil(1usize << d) > group_size {
        d += 1;
    }
    d
}

/// Moments of every node (heap order) into `nodes`, from tree-order masses and smoothing lengths.
pub(super) fn moments(tree: &Tree, m: &[f64], h: &[f64], theta: f64, nodes: &mut Vec<Node>) {
    let (x, y, z) = tree.coordinates();
    let nleaves = tree.leaf_count();
    let first_leaf = nleaves - 1;
    nodes.clear();
    nodes.resize(tree.node_count(), Node::default());
    nodes[first_leaf..]
        .par_iter_mut()
        .enumerate()
        .for_each(|(l, node)| {
            let (s, e) = tree.leaf_range(l);
            *node = leaf_moments(x, y, z, m, h, s as usize, e as usize);
        });
    for depth in (0..tree.depth()).rev() {
        let start = (1usize << depth) - 1;
        let end = (1usize << (depth + 1)) - 1;
        let (upper, lower) = nodes.split_at_mut(end);
        upper[start..]
            .par_iter_mut()
            .enumerate()
            .for_each(|(i, node)| {
                let k = start + i;
                *node = parent_moments(&lower[2 * k + 1 - end], &lower[2 * k + 2 - end]);
            });
    }
    nodes.par_iter_mut().enumerate().for_each(|(k, node)| {
        node.open2 = open2(node, &tree.node_bounds(k), theta);
    });
}

/// The moments of the leaf of tree-order particles `s..e` (`open2` left 0).
pub(super) fn leaf_moments(
    x: &[f64],
    y: &[f64],
    z: &[f64],
    m: &[f64],
    h: &[f64],
    s: usize,
    e: usize,
) -> Node {
    let mut mass = 0.0;
    let mut mx = [0.0; 3];
    let mut h_max = 0.0f64;
    let mut h_min = f64::INFINITY;
    for t in s..e {
        h_min = h_min.min(h[t]);
        mass += m[t];
        mx[0] += m[t] * x[t];
        mx[1] += m[t] * y[t];
        mx[2] += m[t] * z[t];
        h_max = h_max.max(h[t]);
    }
    let com = if mass > 0.0 {
        [mx[0] / mass, mx[1] / mass, mx[2] / mass]
    } else {
        [x[s], y[s], z[s]]
    };
    let mut quad = [0.0; 6];
    for t in s..e {
        add_quadrupole(
            &mut quad,
            m[t],
            [x[t] - com[0], y[t] - com[1], z[t] - com[2]],
        );
    }
    Node {
        mass,
        com,
        quad,
        h_max,
        h_min,
        open2: 0.0,
    }
}

/// The moments of a node from those of its children `a` (left) and `b` (`open2` left 0).
pub(super) fn parent_moments(a: &Node, b: &Node) -> Node {
    let mass = a.mass + b.mass;
    let com = if mass > 0.0 {
        [
            (a.mass * a.com[0] + b.mass * b.com[0]) / mass,
            (a.mass * a.com[1] + b.mass * b.com[1]) / mass,
            (a.mass * a.com[2] + b.mass * b.com[2]) / mass,
        ]
    } else {
        a.com
    };
    let mut quad = [0.0; 6];
    for c in [a, b] {
        for (q, &qc) in quad.iter_mut().zip(&c.quad) {
            *q += qc;
        }
        add_quadrupole(
            &mut quad,
            c.mass,
            [c.com[0] - com[0], c.com[1] - com[1], c.com[2] - com[2]],
        );
    }
    Node {
        mass,
        com,
        quad,
        h_max: a.h_max.max(b.h_max),
        h_min: a.h_min.min(b.h_min),
        open2: 0.0,
    }
}

/// (b_max/θ)² of `node` with box `b` (b_max: the distance from its centre of mass to the
/// farthest corner of its box).
pub(super) fn open2(node: &Node, b: &Aabb, theta: f64) -> f64 {
    let b_max = ((0..3)
        .map(|a| {
            (node.com[a] - b.lo[a])
                .abs()
                .max((b.hi[a] - node.com[a]).abs())
                .powi(2)
        })
        .sum::<f64>())
    .sqrt();
    // θ = 0 gives b_max/θ = ∞ (or NaN for a single point, b_max = 0): never accepted.
    let open = b_max / theta;
    if open.is_nan() {
        f64::INFINITY
    } else {
        open * open
    }
}

/// The deepest level of the gravity tree whose nodes hold the partial sums of
/// [`restore_momenta`]: the sums run at depth `min(group depth, MAX_SUM_DEPTH)`.
pub(super) const MAX_SUM_DEPTH: u32 = 15;

/// The depth of the partial sums of [`restore_momenta`] for a gravity tree whose walk groups sit
/// at depth `group_depth` (at most the tree's depth): nodes of at least a group each, so that the
/// partials take less memory than the particles (and a distributed run, cut at most at the group
/// depth, owns whole sum nodes).
pub(super) fn sum_depth(group_depth: u32) -> u32 {
    group_depth.min(MAX_SUM_DEPTH)
}

/// The tree-order ranges of the nodes at depth [`sum_depth`] of `tree`, in node order, into
/// `out`.
pub(super) fn sum_ranges(tree: &Tree, group_depth: u32, out: &mut Vec<TreeRange>) {
    let d = sum_depth(group_depth);
    let first = (1usize << d) - 1;
    out.clear();
    out.extend((first..2 * first + 1).map(|k| tree.node_range(k)));
}

/// How the per-node partial sums of [`restore_momenta`] become totals: added in node order, on
/// one process by [`LocalSums`]; across ranks, by gathering every rank's partials first.
pub(super) trait PartialSums {
    /// Σ of `parts` (this process's nodes, in node order) and of every other rank's, added one by
    /// one in node order from zero.
    fn total<const K: usize>(&self, parts: &[[f64; K]]) -> Result<[f64; K]>;
}

/// The partial sums of one process: all nodes are here.
pub(super) struct LocalSums;

impl PartialSums for LocalSums {
    fn total<const K: usize>(&self, parts: &[[f64; K]]) -> Result<[f64; K]> {
        Ok(fold_sums(parts))
    }
}

/// Σ of `parts` added in order from zero.
pub(super) fn fold_sums<const K: usize>(parts: &[[f64; K]]) -> [f64; K] {
    parts.iter().fold([0.0; K], |mut s, p| {
        for (a, b) in s.iter_mut().zip(p) {
            *a += b;
        }
        s
    })
}

/// Σ_i f(i) over each range of `ranges` (in parallel, each range in order from zero), so that the
/// sums (and the result) do not depend on the number of threads.
fn node_sums<const K: usize>(
    ranges: &[TreeRange],
    f: impl Fn(usize) -> [f64; K] + Sync,
    out: &mut Vec<[f64; K]>,
) {
    ranges
        .par_iter()
        .map(|&(a, b)| {
            let mut s = [0.0; K];
            for i in a as usize..b as usize {
                for (a, b) in s.iter_mut().zip(f(i)) {
                    *a += b;
                }
            }
            s
        })
        .collect_into_vec(out);
}

/// The buffers of [`restore_momenta`]'s partial sums (kept across steps).
#[derive(Default)]
pub(super) struct MomentumSums {
    /// Tree-order ranges of the sum nodes.
    pub(super) ranges: Vec<TreeRange>,
    force: Vec<[f64; 7]>,
    torque: Vec<[f64; 9]>,
}

/// Removes the net force F = Σ m a and the net torque of the accelerations `acc` (tree order,
/// positions `x`, `y`, `z`, masses `m`) by the smallest change in the norm Σ_i m_i |δa_i|² / w_i,
/// w_i = |a_i| ("Momentum" in the module docs). The sums run over the nodes `ranges` (the
/// nodes of depth [`sum_depth`], local indices into the slices) and become totals by `sums`.
///
/// Minimising that norm under the two linear constraints Σ m (a + δa) = 0 and
/// Σ m x × (a + δa) = 0 with Lagrange multipliers gives δa_i = w_i (λ + μ × d_i), d_i = x_i − c
/// about the w-weighted centre c = Σ m w x / W, W = Σ m w (where both parts decouple):
/// λ = −F / W, and I_w μ = −τ_c with τ_c = Σ m d × a the torque about c and
/// I_w = Σ m w (|d|² 1 − d dᵀ) the w-weighted inertia tensor. The change of each acceleration is
/// |δa_i| ≤ |a_i| (|λ| + |μ| |d_i|): a relative change of the order of |F| / Σ m|a|, below the
/// walk's own error. Where I_w is singular (all particles on a line) only F is removed.
pub(super) fn restore_momenta(
    x: &[f64],
    y: &[f64],
    z: &[f64],
    m: &[f64],
    acc: &mut [Vec3],
    buffers: &mut MomentumSums,
    sums: &impl PartialSums,
) -> Result<()> {
    let acc_r: &[Vec3] = acc;
    let MomentumSums {
        ranges,
        force,
        torque,
    } = buffers;
    node_sums(
        ranges,
        |i| {
            let a = acc_r[i];
            let mw = m[i] * norm(&a);
            [
                mw,
                mw * x[i],
                mw * y[i],
                mw * z[i],
                m[i] * a[0],
                m[i] * a[1],
                m[i] * a[2],
            ]
        },
        force,
    );
    let [w_sum, sx, sy, sz, fx, fy, fz] = sums.total(force)?;
    if !(w_sum > 0.0 && w_sum.is_finite()) {
        return Ok(());
    }
    let c = [sx / w_sum, sy / w_sum, sz / w_sum];
    let lambda = [-fx / w_sum, -fy / w_sum, -fz / w_sum];
    // τ_c and I_w = [xx, xy, xz, yy, yz, zz] about c.
    node_sums(
        ranges,
        |i| {
            let a = acc_r[i];
            let d = [x[i] - c[0], y[i] - c[1], z[i] - c[2]];
            let mi = m[i];
            let mw = mi * norm(&a);
            let d2 = norm2(&d);
            [
                mi * (d[1] * a[2] - d[2] * a[1]),
                mi * (d[2] * a[0] - d[0] * a[2]),
                mi * (d[0] * a[1] - d[1] * a[0]),
                mw * (d2 - d[0] * d[0]),
                -mw * d[0] * d[1],
                -mw * d[0] * d[2],
                mw * (d2 - d[1] * d[1]),
                -mw * d[1] * d[2],
                mw * (d2 - d[2] * d[2]),
            ]
        },
        torque,
    );
    let [tx, ty, tz, ixx, ixy, ixz, iyy, iyz, izz] = sums.total(torque)?;
    // μ = −I_w⁻¹ τ_c by the adjugate, where I_w is well conditioned (det ≥ 10⁻¹⁰ (tr/3)³; a
    // positive semi-definite matrix of trace tr has det ≤ (tr/3)³).
    let cof = [
        iyy * izz - iyz * iyz,
        ixz * iyz - ixy * izz,
        ixy * iyz - ixz * iyy,
        ixx * izz - ixz * ixz,
        ixy * ixz - ixx * iyz,
        ixx * iyy - ixy * ixy,
    ];
    let det = ixx * cof[0] + ixy * cof[1] + ixz * cof[2];
    let tr = (ixx + iyy + izz) / 3.0;
    let mu = if det.is_finite() && det > 1e-10 * tr * tr * tr {
        [
            -(cof[0] * tx + cof[1] * ty + cof[2] * tz) / det,
            -(cof[1] * tx + cof[3] * ty + cof[4] * tz) / det,
            -(cof[2] * tx + cof[4] * ty + cof[5] * tz) / det,
        ]
    } else {
        [0.0; 3]
    };
    acc.par_iter_mut().enumerate().for_each(|(i, a)| {
        let w = norm(a);
        let d = [x[i] - c[0], y[i] - c[1], z[i] - c[2]];
        a[0] += w * (lambda[0] + mu[1] * d[2] - mu[2] * d[1]);
        a[1] += w * (lambda[1] + mu[2] * d[0] - mu[0] * d[2]);
        a[2] += w * (lambda[2] + mu[0] * d[1] - mu[1] * d[0]);
    });
    Ok(())
}

/// Adds m (3 d_a d_b − d² δ_ab) to a traceless quadrupole (xx, xy, xz, yy, yz, zz).
#[inline]
fn add_quadrupole(q: &mut [f64; 6], m: f64, d: Vec3) {
    let d2 = norm2(&d);
    q[0] += m * (3.0 * d[0] * d[0] - d2);
    q[1] += m * 3.0 * d[0] * d[1];
    q[2] += m * 3.0 * d[0] * d[2];
    q[3] += m * (3.0 * d[1] * d[1] - d2);
    q[4] += m * 3.0 * d[1] * d[2];
    q[5] += m * (3.0 * d[2] * d[2] - d2);
}

/// Scratch of one run of groups.
#[derive(Default)]
pub(super) struct Scratch {
    pub(super) stack: Vec<usize>,
    pub(super) cells: Cells,
    pub(super) far: Vec<TreeRange>,
    pub(super) near: Vec<TreeRange>,
    sums: Sums,
    f32: F32Scratch,
    id: Vec<u32>,
    pub(super) counts: [u64; 4],
}

struct Walk<'a, S: Softening> {
    solver: &'a BarnesHut<S>,
    tree: &'a Tree,
    nodes: &'a [Node],
    /// Scratch of the runs of groups, one per task at a time, kept across calls.
    scratch: &'a Pool<Scratch>,
    sources: &'a Sources<'a>,
    support: f64,
    /// Diagonal of the root box (the largest distance of any pair).
    diagonal: f64,
    /// Largest over smallest mass.
    mass_ratio: f64,
}

impl<S: Softening> Walk<'_, S> {
    /// Groups `g0..g1` (heap node numbers of one depth) in parallel; `acc`, `pot` are their
    /// targets' outputs (tree order). Returns the interaction counts.
    fn groups(&self, g0: usize, g1: usize, acc: &mut [Vec3], pot: &mut [f64]) -> [u64; 4] {
        const GRAIN: usize = 4;
        if g1 - g0 <= GRAIN {
            // Every list of the scratch is cleared before use: the result does not depend on
            // which scratch a task gets.
            self.scratch.with(|scratch| {
                scratch.counts = [0; 4];
                let base = self.tree.node_range(g0).0 as usize;
                for g in g0..g1 {
                    let (s, e) = self.tree.node_range(g);
                    let (s, e) = (s as usize - base, e as usize - base);
                    self.group(g, scratch, &mut acc[s..e], &mut pot[s..e]);
                }
                scratch.counts
            })
        } else {
            let mid = (g0 + g1) / 2;
            let split = (self.tree.node_range(mid).0 - self.tree.node_range(g0).0) as usize;
            let (a0, a1) = acc.split_at_mut(split);
            let (p0, p1) = pot.split_at_mut(split);
            let (c0, c1) = rayon::join(
                || self.groups(g0, mid, a0, p0),
                || self.groups(mid, g1, a1, p1),
            );
            [c0[0] + c1[0], c0[1] + c1[1], c0[2] + c1[2], c0[3] + c1[3]]
        }
    }

    /// Builds the interaction lists of group node `g` and evaluates them for its targets.
    fn group(&self, g: usize, sc: &mut Scratch, acc: &mut [Vec3], pot: &mut [f64]) {
        let tree = self.tree;
        let first_leaf = tree.leaf_count() - 1;
        let group_box: Aabb = tree.node_bounds(g);
        let group_soft = self.support * self.nodes[g].h_max;
        sc.cells.clear();
        sc.far.clear();
        sc.near.clear();
        sc.stack.clear();
        sc.stack.push(0);
        let mut nearest_cell2 = f64::INFINITY;
        let mut h_min = self.nodes[g].h_min;
        while let Some(k) = sc.stack.pop() {
            let node = &self.nodes[k];
            let soft = group_soft.max(self.support * node.h_max);
            let separated = group_box.distance2_to_box(&tree.node_bounds(k)) > soft * soft;
            let d2 = group_box.distance2_to_point(&node.com);
            if separated && d2 > node.open2 {
                sc.cells.push(node.com, node.mass, &node.quad);
                nearest_cell2 = nearest_cell2.min(d2);
            } else if k >= first_leaf {
                let range = tree.leaf_range(k - first_leaf);
                if !separated {
                    h_min = h_min.min(node.h_min);
                }
                let list = if separated { &mut sc.far } else { &mut sc.near };
                // Adjacent leaves join into one range.
                match list.last_mut() {
                    Some(last) if last.1 == range.0 => last.1 = range.1,
                    _ => list.push(range),
                }
            } else {
                sc.stack.push(2 * k + 2);
                sc.stack.push(2 * k + 1);
            }
        }

        let (s, e) = tree.node_range(g);
        let group = Group {
            node: &self.nodes[g],
            bounds: group_box,
            targets: (s as usize, e as usize),
            h_min,
            nearest_cell2,
        };
        evaluate(
            self.solver,
            self.sources,
            self.diagonal,
            self.mass_ratio,
            &group,
            sc,
            acc,
            pot,
        );
    }
}

/// One group of the walk with its lists built: its node, box, targets (in the numbering of the
/// sources), the smallest h of it and of its near sources, and the squared distance of its
/// nearest cell.
pub(super) struct Group<'a> {
    pub(super) node: &'a Node,
    pub(super) bounds: Aabb,
    pub(super) targets: (usize, usize),
    pub(super) h_min: f64,
    pub(super) nearest_cell2: f64,
}

/// Evaluates the interaction lists in `sc` (cells, far and near ranges of `src`) for the targets
/// of `group`, into `acc` and `pot` (a·G and φ·G, the group's targets in order). `diagonal` is
/// that of the root box, `mass_ratio` the largest over the smallest mass of all particles.
#[allow(clippy::too_many_arguments)]
pub(super) fn evaluate<S: Softening>(
    solver: &BarnesHut<S>,
    src: &Sources,
    diagonal: f64,
    mass_ratio: f64,
    group: &Group,
    sc: &mut Scratch,
    acc: &mut [Vec3],
    pot: &mut [f64],
) {
    let (s, e) = group.targets;
    let group_box = group.bounds;
    let h_min = group.h_min;
    let nearest_cell2 = group.nearest_cell2;
    let group_soft = solver.kernel.support() * group.node.h_max;
    sc.id.clear();
    sc.id.extend(s as u32..e as u32);
    let targets = Targets {
        x: &src.x[s..e],
        y: &src.y[s..e],
        z: &src.z[s..e],
        h_inv: &src.h_inv[s..e],
        id: &sc.id,
    };
    let n = e - s;
    sc.sums.reset(n);
    let single = solver.single_precision;
    let centre = [
        0.5 * (group_box.lo[0] + group_box.hi[0]),
        0.5 * (group_box.lo[1] + group_box.hi[1]),
        0.5 * (group_box.lo[2] + group_box.hi[2]),
    ];
    // Cells in f32 (see `cells_f32`) unless their distances span too many decades.
    let scale = nearest_cell2.sqrt();
    if single && sc.cells.len() > 0 && scale > 0.0 && diagonal <= F32_RANGE * scale {
        cells_f32(
            &targets,
            &sc.cells,
            centre,
            scale,
            &mut sc.f32,
            &mut sc.sums,
        );
    } else {
        cells(&targets, &sc.cells, &mut sc.sums);
    }
    for &(a, b) in &sc.far {
        far(&targets, &src.range(a as usize, b as usize), &mut sc.sums);
    }
    let ge = group_box.extent();
    let near_scale = ge[0].max(ge[1]).max(ge[2]) + group_soft;
    let mass_scale = group.node.mass / n as f64;
    let nt = n as u64;
    let near_pairs = nt * crate::tree::ranges_len(&sc.near) as u64;
    if single && !sc.near.is_empty() && near_f32_fits(near_scale, h_min, diagonal, mass_ratio) {
        sc.counts[3] += near_f32(
            &solver.kernel,
            &targets,
            src,
            &sc.near,
            centre,
            near_scale,
            mass_scale,
            &mut sc.f32,
            &mut sc.sums,
        );
    } else {
        for &(a, b) in &sc.near {
            near(
                &solver.kernel,
                &targets,
                &src.range(a as usize, b as usize),
                &mut sc.sums,
            );
        }
        sc.counts[3] += near_pairs;
    }
    sc.counts[0] += nt * sc.cells.len() as u64;
    sc.counts[1] += nt * crate::tree::ranges_len(&sc.far) as u64;
    sc.counts[2] += near_pairs;
    let gc = solver.gravitational_constant;
    for (i, (a, p)) in acc.iter_mut().zip(pot.iter_mut()).enumerate() {
        *a = [gc * sc.sums.ax[i], gc * sc.sums.ay[i], gc * sc.sums.az[i]];
        *p = gc * sc.sums.pot[i];
    }
}
