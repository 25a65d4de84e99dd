//! [`DirectSum`]: the O(N²) oracle. Every target sums every other particle, in index order, with
//! the same symmetrised softened pair as the tree's near field.

use super::interact::{near, Sources, Sums, Targets};
use super::softening::Softening;
use super::{check_constant, check_inputs, GravitySolver, GravityWorkspace, Pool};
use crate::comm::Communicator;
use crate::error::{check_lengths, Error, Result};
use crate::kernel::M4;
use crate::math::Vec3;
use rayon::prelude::*;

/// Targets per parallel block (the inner loop runs over them).
const BLOCK: usize = 64;

/// Direct summation over all pairs: a_i = −G Σ_{j≠i} m_j K_ij (x_i − x_j), φ_i = −G Σ_{j≠i} m_j P_ij
/// (see [`super::softening`]). Parallel over blocks of targets; each target's sum runs over j in
/// index order, so the result is bit-identical for any number of threads.
#[derive(Clone, Copy, Debug)]
pub struct DirectSum<S: Softening = M4> {
    /// The kernel whose mass distribution softens gravity.
    pub kernel: S,
    /// G (code units: 1).
    pub gravitational_constant: f64,
}

impl Default for DirectSum<M4> {
    fn default() -> Self {
        DirectSum {
            kernel: M4,
            gravitational_constant: 1.0,
        }
    }
}

impl<S: Softening> DirectSum<S> {
    /// A direct sum with `kernel` softening and G = `gravitational_constant`.
    pub fn new(kernel: S, gravitational_constant: f64) -> Self {
        DirectSum {
            kernel,
            gravitational_constant,
        }
    }

    /// Accelerations and potentials of the particles `targets` only (indices into `positions`),
    /// from all particles: `acceleration[k]`, `potential[k]` belong to `targets[k]`. Cost
    /// O(targets · N); used to measure the tree's error on a sample.
    ///
    /// Errors as [`GravitySolver::accelerations`], and [`crate::Error::InvalidParameter`] for a
    /// target index out of range.
    pub fn accelerations_at(
        &self,
        targets: &[usize],
        positions: &[Vec3],
        masses: &[f64],
        smoothing_lengths: &[f64],
        acceleration: &mut [Vec3],
        potential: &mut [f64],
    ) -> Result<()> {
        check_constant(self.gravitational_constant)?;
        check_inputs(positions, masses, smoothing_lengths)?;
        check_lengths(
            targets.len(),
            &[
                ("acceleration", acceleration.len()),
                ("potential", potential.len()),
            ],
        )?;
        let n = positions.len();
        if let Some(&bad) = targets.iter().find(|&&t| t >= n) {
            return Err(crate::Error::InvalidParameter {
                name: "targets".into(),
                message: format!("index {bad} is out of range for {n} particles"),
            });
        }
        let soa = SoA::new(positions, smoothing_lengths);
        let sources = soa.sources(masses);
        acceleration
            .par_chunks_mut(BLOCK)
            .zip(potential.par_chunks_mut(BLOCK))
            .zip(targets.par_chunks(BLOCK))
            .for_each(|((acc, pot), block)| {
                let pick = |v: &[f64]| block.iter().map(|&t| v[t]).collect::<Vec<f64>>();
                let (x, y, z, h_inv) = (pick(&soa.x), pick(&soa.y), pick(&soa.z), pick(&soa.h_inv));
                let id: Vec<u32> = block.iter().map(|&t| t as u32).collect();
                let t = Targets {
                    x: &x,
                    y: &y,
                    z: &z,
                    h_inv: &h_inv,
                    id: &id,
                };
                self.block(&t, &sources, &mut Sums::default(), acc, pot);
            });
        Ok(())
    }

    /// [`GravitySolver::accelerations`] with the buffers of `workspace` (kept by the caller
    /// across calls; the result does not depend on their content): after a first call with as
    /// many particles, a call allocates nothing proportional to N.
    pub fn accelerations_in(
        &self,
        workspace: &mut GravityWorkspace,
        positions: &[Vec3],
        masses: &[f64],
        smoothing_lengths: &[f64],
        acceleration: &mut [Vec3],
        potential: &mut [f64],
    ) -> Result<()> {
        check_constant(self.gravitational_constant)?;
        check_inputs(positions, masses, smoothing_lengths)?;
        let n = positions.len();
        check_lengths(
            n,
            &[
                ("acceleration", acceleration.len()),
                ("potential", potential.len()),
            ],
        )?;
        let ws = &mut workspace.direct;
        ws.soa.load(positions, smoothing_lengths);
        ws.id.clear();
        ws.id.extend(0..n as u32);
        let (soa, id, pool) = (&ws.soa, &ws.id, &ws.sums);
        let sources = soa.sources(masses);
        acceleration
            .par_chunks_mut(BLOCK)
            .zip(potential.par_chunks_mut(BLOCK))
            .enumerate()
            .for_each(|(b, (acc, pot))| {
                let (s, e) = (b * BLOCK, b * BLOCK + acc.len());
                let t = Targets {
                    x: &soa.x[s..e],
                    y: &soa.y[s..e],
                    z: &soa.z[s..e],
                    h_inv: &soa.h_inv[s..e],
                    id: &id[s..e],
                };
                pool.with(|sums| self.block(&t, &sources, sums, acc, pot));
            });
        Ok(())
    }

    fn block(
        &self,
        t: &Targets,
        sources: &Sources,
        sums: &mut Sums,
        acc: &mut [Vec3],
        pot: &mut [f64],
    ) {
        sums.reset(t.x.len());
        near(&self.kernel, t, sources, sums);
        let g = self.gravitational_constant;
        for (i, (a, p)) in acc.iter_mut().zip(pot.iter_mut()).enumerate() {
            *a = [g * sums.ax[i], g * sums.ay[i], g * sums.az[i]];
            *p = g * sums.pot[i];
        }
    }
}

impl<S: Softening> DirectSum<S> {
    /// The direct sum of particles spread over the ranks of `comm`, bit for bit the
    /// single-process [`DirectSum::accelerations_in`] of the whole set, for any number of ranks.
    /// Each rank holds a contiguous run of original indices, `first..first + n` (`n` its
    /// particles), the runs in rank order and together `0..N` (the split of
    /// [`distributed::scatter`](crate::distributed::scatter)); it gets the accelerations and
    /// potentials of its own particles.
    ///
    /// The sources pass block by block, in rank order: in round `b` rank `b` sends its particles
    /// to every other rank, and every rank adds their pull to the sums of its targets. Each
    /// target thus sums every source in index order, as the single-process sum does, holding at
    /// most its own particles and one other rank's.
    ///
    /// Collective: every rank of `comm` must call it.
    ///
    /// # Errors
    /// As [`DirectSum::accelerations_in`] for this rank's particles; [`Error::InvalidParameter`]
    /// naming `first` on every rank when the runs are not contiguous from 0 in rank order;
    /// [`Error::Communication`] from `comm`.
    #[allow(clippy::too_many_arguments)]
    pub fn accelerations_distributed<C: Communicator>(
        &self,
        comm: &C,
        first: usize,
        positions: &[Vec3],
        masses: &[f64],
        smoothing_lengths: &[f64],
        acceleration: &mut [Vec3],
        potential: &mut [f64],
    ) -> Result<()> {
        check_constant(self.gravitational_constant)?;
        let n = positions.len();
        check_lengths(
            n,
            &[
                ("masses", masses.len()),
                ("smoothing_length", smoothing_lengths.len()),
                ("acceleration", acceleration.len()),
                ("potential", potential.len()),
            ],
        )?;
        if n > 0 {
            check_inputs(positions, masses, smoothing_lengths)?;
        }
        let (rank, size) = (comm.rank(), comm.size());
        let runs = comm.all_to_all(vec![vec![first as u64, n as u64]; size])?;
        let mut next = 0u64;
        for (r, run) in runs.iter().enumerate() {
            if run.len() != 2 || run[0] != next {
                return Err(Error::InvalidParameter {
                    name: "first".into(),
                    message: format!(
                        "rank {r}'s particles do not start at index {next}: the ranks must hold \
                         contiguous runs of indices in rank order"
                    ),
                });
            }
            next += run[1];
        }
        if next > u32::MAX as u64 {
            return Err(Error::InvalidParameter {
                name: "particles".into(),
                message: format!("{next} particles exceed the 32-bit indices"),
            });
        }
        let soa = SoA::new(positions, smoothing_lengths);
        let id: Vec<u32> = (first as u32..(first + n) as u32).collect();
        let mut sums: Vec<Sums> = (0..n.div_ceil(BLOCK))
            .map(|b| {
                let mut s = Sums::default();
                s.reset(BLOCK.min(n - b * BLOCK));
                s
            })
            .collect();
        let own: Vec<[f64; 5]> = (0..n)
            .map(|i| [soa.x[i], soa.y[i], soa.z[i], masses[i], soa.h_inv[i]])
            .collect();
        for (b, run) in runs.iter().enumerate() {
            let send = if b == rank {
                vec![own.clone(); size]
            } else {
                vec![Vec::new(); size]
            };
            let got = comm.all_to_all(send)?;
            let block = got.get(b).map(Vec::as_slice).unwrap_or_default();
            let column = |k: usize| block.iter().map(|r| r[k]).collect::<Vec<f64>>();
            let (x, y, z, m, h_inv) = (column(0), column(1), column(2), column(3), column(4));
            let sources = Sources {
                x: &x,
                y: &y,
                z: &z,
                m: &m,
                h_inv: &h_inv,
                first_id: run[0] as u32,
            };
            sums.par_iter_mut().enumerate().for_each(|(k, sum)| {
                let (s, e) = (k * BLOCK, (k * BLOCK + BLOCK).min(n));
                let t = Targets {
                    x: &soa.x[s..e],
                    y: &soa.y[s..e],
                    z: &soa.z[s..e],
                    h_inv: &soa.h_inv[s..e],
                    id: &id[s..e],
                };
                near(&self.kernel, &t, &sources, sum);
            });
        }
        let g = self.gravitational_constant;
        for (k, sum) in sums.iter().enumerate() {
            for i in 0..sum.ax.len() {
                let t = k * BLOCK + i;
                acceleration[t] = [g * sum.ax[i], g * sum.ay[i], g * sum.az[i]];
                potential[t] = g * sum.pot[i];
            }
        }
        Ok(())
    }
}

impl<S: Softening> GravitySolver for DirectSum<S> {
    fn accelerations(
        &self,
        positions: &[Vec3],
        masses: &[f64],
        smoothing_lengths: &[f64],
        acceleration: &mut [Vec3],
        potential: &mut [f64],
    ) -> Result<()> {
        self.accelerations_in(
            &mut GravityWorkspace::default(),
            positions,
            masses,
            smoothing_lengths,
            acceleration,
            potential,
        )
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
        DirectSum::accelerations_in(
            self,
            workspace,
            positions,
            masses,
            smoothing_lengths,
            acceleration,
            potential,
        )
    }
}

/// The direct sum's buffers in a [`GravityWorkspace`]: positions and 1/h as structure of arrays,
/// the identifiers 0..N, and the per-block sums.
#[derive(Default)]
pub(super) struct DirectBuffers {
    soa: SoA,
    id: Vec<u32>,
    sums: Pool<Sums>,
}

impl DirectBuffers {
    /// Particles of the last call (0 before the first).
    pub(super) fn len(&self) -> usize {
        self.id.len()
    }
}

/// Positions and 1/h as structure of arrays.
#[derive(Default)]
struct SoA {
    x: Vec<f64>,
    y: Vec<f64>,
    z: Vec<f64>,
    h_inv: Vec<f64>,
}

impl SoA {
    fn new(positions: &[Vec3], smoothing_lengths: &[f64]) -> SoA {
        let mut soa = SoA::default();
        soa.load(positions, smoothing_lengths);
        soa
    }

    /// Overwrites the arrays with `positions` and 1/`smoothing_lengths`, reusing their allocations.
    fn load(&mut self, positions: &[Vec3], smoothing_lengths: &[f64]) {
        for (k, v) in [&mut self.x, &mut self.y, &mut self.z]
            .into_iter()
            .enumerate()
        {
            v.clear();
            v.extend(positions.iter().map(|p| p[k]));
        }
        self.h_inv.clear();
        self.h_inv
            .extend(smoothing_lengths.iter().map(|&h| 1.0 / h));
    }

    fn sources<'a>(&'a self, masses: &'a [f64]) -> Sources<'a> {
        Sources {
            x: &self.x,
            y: &self.y,
            z: &self.z,
            m: masses,
            h_inv: &self.h_inv,
            first_id: 0,
        }
    }
}
