//! Self-gravity, softened by the SPH kernel: a direct-sum oracle and a Barnes–Hut tree code.
//!
//! Each particle's mass is spread as the smoothing kernel W(r, h), so that gravity acts on the same
//! mass distribution as the hydrodynamics (Hernquist & Katz 1989, ApJS 70, 419; Price & Monaghan
//! 2007, MNRAS 374, 1347). The pair interaction uses both smoothing lengths symmetrically,
//!
//! a_i = −G Σ_{j≠i} m_j ½[K(r_ij, h_i) + K(r_ij, h_j)] (x_i − x_j),
//! φ_i = −G Σ_{j≠i} m_j ½[P(r_ij, h_i) + P(r_ij, h_j)],
//!
//! with K = m(<r)/r³ and P = −φ/(G m) of one kernel-spread unit mass ([`softening`]), so the pair
//! force is antisymmetric (momentum is conserved) and exactly Newtonian for
//! r_ij ≥ 2 max(h_i, h_j). The self-pair is left out of φ_i (it is a constant that would only
//! shift the energy). Every solver uses this same pair.
//!
//! | item | what it is |
//! |---|---|
//! | [`GravitySolver`] | the interface: positions, masses, h → accelerations and potentials |
//! | [`DirectSum`] | O(N²) over all pairs, parallel and deterministic: the oracle |
//! | [`BarnesHut`] | tree code, monopole + quadrupole, group walk, θ = 0.5 by default; its net force and torque removed |
//! | [`compute_gravity`] / [`GravityOptions`] | the run-time choice (solver, θ, G, kernel) |
//! | [`compute_gravity_in`] / [`GravityWorkspace`] | the same with buffers kept across steps |
//! | [`potential_energy`] | E_pot = ½ Σ m_i φ_i |
//! | [`rms_relative_error`] | √⟨\|Δa\|²/\|a\|²⟩ of one force field against another |
//! | [`softening::Softening`] | K and P for [`M4`] and [`WendlandC4`] |
//!
//! The direct sum conserves linear and angular momentum to round-off by this symmetry. A tree
//! code's forces are not mutual (a cell's pull on a group is not the reverse of the group's pull
//! on the cell's particles), so [`BarnesHut`] removes the net force and net torque its far field
//! leaves (~10⁻⁵ of Σ m|a|) by the smallest weighted change of the accelerations ("Momentum" in
//! the docs of `barnes_hut`): both are then conserved to round-off as well.
//!
//! Both solvers are bit-identical for any number of threads. Accelerations are *written*, not
//! added: a caller combining gravity with hydrodynamics sums them itself.
//!
//! Units: code units with G a parameter (G = 1 for M☉, R☉ stellar runs in code units).
//!
//! Dependencies: [`error`](crate::error), [`math`](crate::math), [`kernel`](crate::kernel),
//! [`tree`](crate::tree).

mod barnes_hut;
mod direct;
mod distributed;
mod interact;
pub mod point_mass;
mod real;
pub mod softening;

pub use barnes_hut::{
    check_opening_angle, BarnesHut, TreeGravityStats, DEFAULT_GRAVITY_LEAF_SIZE,
    DEFAULT_GROUP_SIZE, DEFAULT_OPENING_ANGLE, MAX_OPENING_ANGLE,
};
pub use direct::DirectSum;
pub use distributed::{DistributedGravity, DistributedGravityStats};
pub use softening::Softening;

use crate::error::{check_lengths, Error, Result};
use crate::kernel::{KernelChoice, WendlandC4, M4};
use crate::math::norm2;
use crate::math::Vec3;
use crate::particles::{check_finite, check_finite_vectors, check_positions};
use std::fmt;
use std::str::FromStr;
use std::sync::Mutex;

/// A self-gravity solver.
pub trait GravitySolver {
    /// Writes the acceleration a_i and the potential φ_i (per unit mass, `grpot`) of every particle
    /// (see the module docs for the pair law), overwriting `acceleration` and `potential`. All
    /// slices are in the same particle order and of the same length. Runs on the current rayon
    /// pool; the result does not depend on its size.
    ///
    /// Errors: [`Error::LengthMismatch`] for slices of different lengths;
    /// [`Error::InvalidParticle`] for a non-finite position, a mass that is not finite and > 0, or
    /// a smoothing length that is not finite and > 0; [`Error::InvalidParameter`] for no particles
    /// or a bad solver parameter (G, θ).
    fn accelerations(
        &self,
        positions: &[Vec3],
        masses: &[f64],
        smoothing_lengths: &[f64],
        acceleration: &mut [Vec3],
        potential: &mut [f64],
    ) -> Result<()>;

    /// [`accelerations`](Self::accelerations) with the buffers of `workspace`, kept by the caller
    /// across calls (same result, same errors). The default ignores the workspace; [`BarnesHut`]
    /// and [`DirectSum`] use it.
    fn accelerations_in(
        &self,
        workspace: &mut GravityWorkspace,
        positions: &[Vec3],
        masses: &[f64],
        smoothing_lengths: &[f64],
        acceleration: &mut [Vec3],
        potential: &mut [f64],
    ) -> Result<()> {
        let _ = workspace;
        self.accelerations(
            positions,
            masses,
            smoothing_lengths,
            acceleration,
            potential,
        )
    }
}

/// The buffers of the gravity solvers, kept by a caller across steps (one per particle set) so
/// that, after a first call with as many particles, a call of [`compute_gravity_in`] (or
/// [`BarnesHut::compute_in`], [`DirectSum::accelerations_in`]) allocates nothing proportional to N,
/// except the tree itself, which the tree code still builds anew each call.
///
/// Held: the gravity tree (leaf size [`BarnesHut::leaf_size`]); masses, h and 1/h in tree order;
/// the node moments; the accelerations and potentials in tree order; the walk's per-task scratch
/// (interaction lists, f32 copies of targets and sources, per-target sums), one per task running
/// at a time; the direct sum's structure-of-arrays copies. The result of a call never depends on
/// what the workspace held before.
#[derive(Default)]
pub struct GravityWorkspace {
    tree: barnes_hut::TreeBuffers,
    direct: direct::DirectBuffers,
}

impl GravityWorkspace {
    /// An empty workspace (it grows on the first call).
    pub fn new() -> Self {
        Self::default()
    }
}

#[cfg(test)]
impl GravityWorkspace {
    /// Addresses of the tree code's N-sized buffers and the number of pooled scratches.
    fn tree_buffer_addresses(&self) -> ([usize; 6], usize) {
        self.tree.addresses()
    }
}

impl fmt::Debug for GravityWorkspace {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("GravityWorkspace")
            .field("tree_particles", &self.tree.len())
            .field("direct_particles", &self.direct.len())
            .finish_non_exhaustive()
    }
}

/// Scratch buffers of parallel tasks kept across calls: a task takes one (a fresh one when none is
/// free) and puts it back, so there are at most as many as tasks ran at once. A task must not
/// depend on a buffer's earlier content.
pub(crate) struct Pool<T>(Mutex<Vec<T>>);

impl<T> Default for Pool<T> {
    fn default() -> Self {
        Pool(Mutex::new(Vec::new()))
    }
}

impl<T> Pool<T> {
    /// Buffers in the pool now (tests).
    #[cfg(test)]
    pub(crate) fn len(&self) -> usize {
        self.0.lock().map(|v| v.len()).unwrap_or(0)
    }
}

impl<T: Default> Pool<T> {
    /// Runs `f` on a buffer of the pool.
    pub(crate) fn with<R>(&self, f: impl FnOnce(&mut T) -> R) -> R {
        // A poisoned lock (a panic elsewhere) only costs the reuse.
        let mut item = self
            .0
            .lock()
            .ok()
            .and_then(|mut v| v.pop())
            .unwrap_or_default();
        let result = f(&mut item);
        if let Ok(mut v) = self.0.lock() {
            v.push(item);
        }
        result
    }
}

/// Which solver [`compute_gravity`] runs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum SolverKind {
    /// [`BarnesHut`] (`tree`, the default).
    #[default]
    Tree,
    /// [`DirectSum`] (`direct`).
    Direct,
}

impl SolverKind {
    /// The name a user writes (`tree`, `direct`).
    pub const fn name(self) -> &'static str {
        match self {
            SolverKind::Tree => "tree",
            SolverKind::Direct => "direct",
        }
    }
}

impl fmt::Display for SolverKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for SolverKind {
    type Err = Error;

    /// Parses `tree` or `direct`.
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "tree" => Ok(SolverKind::Tree),
            "direct" => Ok(SolverKind::Direct),
            _ => Err(Error::InvalidParameter {
                name: "solver".into(),
                message: format!("unknown solver '{s}'; choices are: tree, direct"),
            }),
        }
    }
}

/// The run-time choice of a gravity solver.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GravityOptions {
    /// Tree or direct sum.
    pub solver: SolverKind,
    /// Opening angle θ of the tree.
    pub opening_angle: f64,
    /// G.
    pub gravitational_constant: f64,
    /// The kernel whose mass distribution softens gravity (`m4-table` softens as `m4`).
    pub kernel: KernelChoice,
}

impl Default for GravityOptions {
    fn default() -> Self {
        GravityOptions {
            solver: SolverKind::Tree,
            opening_angle: DEFAULT_OPENING_ANGLE,
            gravitational_constant: 1.0,
            kernel: KernelChoice::M4,
        }
    }
}

/// Runs the solver of `options` (see [`GravitySolver::accelerations`]; same errors). Returns the
/// tree's statistics (all zero for the direct sum, but for its time in `walk_seconds`). Uses a
/// fresh workspace: see [`compute_gravity_in`].
pub fn compute_gravity(
    options: &GravityOptions,
    positions: &[Vec3],
    masses: &[f64],
    smoothing_lengths: &[f64],
    acceleration: &mut [Vec3],
    potential: &mut [f64],
) -> Result<TreeGravityStats> {
    compute_gravity_in(
        &mut GravityWorkspace::default(),
        options,
        positions,
        masses,
        smoothing_lengths,
        acceleration,
        potential,
    )
}

/// [`compute_gravity`] with the buffers of `workspace`, kept by the caller across steps (same
/// result, same errors; see [`GravityWorkspace`] for what it saves).
pub fn compute_gravity_in(
    workspace: &mut GravityWorkspace,
    options: &GravityOptions,
    positions: &[Vec3],
    masses: &[f64],
    smoothing_lengths: &[f64],
    acceleration: &mut [Vec3],
    potential: &mut [f64],
) -> Result<TreeGravityStats> {
    type Io<'a> = (
        &'a [Vec3],
        &'a [f64],
        &'a [f64],
        &'a mut [Vec3],
        &'a mut [f64],
    );
    fn tree<S: Softening>(
        ws: &mut GravityWorkspace,
        o: &GravityOptions,
        kernel: S,
        (x, m, h, a, p): Io,
    ) -> Result<TreeGravityStats> {
        BarnesHut::new(kernel, o.gravitational_constant, o.opening_angle)
            .compute_in(ws, x, m, h, a, p)
    }
    fn direct<S: Softening>(
        ws: &mut GravityWorkspace,
        o: &GravityOptions,
        kernel: S,
        (x, m, h, a, p): Io,
    ) -> Result<TreeGravityStats> {
        let t0 = std::time::Instant::now();
        DirectSum::new(kernel, o.gravitational_constant).accelerations_in(ws, x, m, h, a, p)?;
        Ok(TreeGravityStats {
            walk_seconds: t0.elapsed().as_secs_f64(),
            ..Default::default()
        })
    }
    let io = (
        positions,
        masses,
        smoothing_lengths,
        &mut *acceleration,
        &mut *potential,
    );
    let (ws, o) = (workspace, options);
    let stats = match (options.solver, options.kernel) {
        (SolverKind::Tree, KernelChoice::M4 | KernelChoice::M4Table) => tree(ws, o, M4, io),
        (SolverKind::Tree, KernelChoice::WendlandC4) => tree(ws, o, WendlandC4, io),
        (SolverKind::Direct, KernelChoice::M4 | KernelChoice::M4Table) => direct(ws, o, M4, io),
        (SolverKind::Direct, KernelChoice::WendlandC4) => direct(ws, o, WendlandC4, io),
    }?;
    // A result that is not finite is an error, never an output.
    const CAUSE: &str = "kernel-softened gravity of this particle set overflowed";
    check_finite_vectors(["ax", "ay", "az"], acceleration, CAUSE)?;
    check_finite("phi", potential, CAUSE)?;
    Ok(stats)
}

/// The total gravitational energy E_pot = ½ Σ m_i φ_i (each pair counted once): the exactly
/// rounded sum of the terms m_i φ_i ([`crate::exact_sum`]), independent of their order, times ½.
pub fn potential_energy(masses: &[f64], potential: &[f64]) -> Result<f64> {
    check_lengths(masses.len(), &[("potential", potential.len())])?;
    Ok(0.5 * crate::exact_sum::exact_sum(masses.iter().zip(potential).map(|(&m, &phi)| m * phi)))
}

/// The rms relative error of `approx` against `exact`, √(mean_i |a_i − e_i|² / |e_i|²), over the
/// particles with e_i ≠ 0.
pub fn rms_relative_error(approx: &[Vec3], exact: &[Vec3]) -> Result<f64> {
    check_lengths(exact.len(), &[("approx", approx.len())])?;
    let (mut sum, mut count) = (0.0, 0usize);
    for (a, e) in approx.iter().zip(exact) {
        let e2 = norm2(e);
        if e2 > 0.0 {
            let d = [a[0] - e[0], a[1] - e[1], a[2] - e[2]];
            sum += (norm2(&d)) / e2;
            count += 1;
        }
    }
    Ok(if count > 0 {
        (sum / count as f64).sqrt()
    } else {
        0.0
    })
}

/// Checks G.
fn check_constant(g: f64) -> Result<()> {
    if g.is_finite() && g > 0.0 {
        Ok(())
    } else {
        Err(Error::InvalidParameter {
            name: "G".into(),
            message: format!("gravitational constant must be a finite number > 0, got {g}"),
        })
    }
}

/// Checks lengths, finite positions, finite m > 0 and finite h > 0; the error names the first bad
/// particle.
fn check_inputs(positions: &[Vec3], masses: &[f64], smoothing_lengths: &[f64]) -> Result<()> {
    let n = positions.len();
    if n == 0 {
        return Err(Error::InvalidParameter {
            name: "particles".into(),
            message: "no particles".into(),
        });
    }
    if n > u32::MAX as usize / 2 {
        return Err(Error::InvalidParameter {
            name: "particles".into(),
            message: format!("{n} particles exceed 32-bit indices"),
        });
    }
    check_lengths(
        n,
        &[
            ("masses", masses.len()),
            ("smoothing_lengths", smoothing_lengths.len()),
        ],
    )?;
    check_positions(positions)?;
    for (index, (&m, &h)) in masses.iter().zip(smoothing_lengths).enumerate() {
        if !(m.is_finite() && m > 0.0) {
            return Err(Error::InvalidParticle {
                index,
                field: "m",
                value: m,
                reason: "mass must be a finite number > 0",
            });
        }
        if !(h.is_finite() && h > 0.0) {
            return Err(Error::InvalidParticle {
                index,
                field: "h",
                value: h,
                reason: "smoothing length must be a finite number > 0",
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests;
