//! The run of [`simulation`](crate::simulation) on particles spread over `K` ranks, bit-identical
//! to the serial [`Simulation`](crate::simulation::Simulation) for every `K`: the same snapshots,
//! `energy.csv` and `bound.csv`, byte for byte.
//!
//! # One rate evaluation on a rank
//! 1. **Decomposition** ([`distributed`](crate::distributed), step 1): the collective top of the
//!    serial tree, every particle (with its whole state: velocity, predicted velocity and energy,
//!    rates, entropy, …) sent to the owner of its subtree, the subtrees rebuilt alone. Particles
//!    thus move between ranks as they move in space, every evaluation. The ranks own contiguous
//!    runs of subtrees balanced by cost (each particle's neighbour count of the last evaluation
//!    plus a fixed part, summed per subtree, split by the exact min-max partition of
//!    [`decomposition::partition`](crate::decomposition::partition)): a re-cut at every
//!    evaluation, free since the top of the tree is computed anyway, and without effect on the
//!    bits.
//! 2. **Smoothing lengths.** Exact N_N: the two-round halo of the distributed h solve. The
//!    StarCrash update: per particle, before the decomposition. Grad-h: a halo within
//!    1.5 · [`LIST_GROWTH`] · support · h_start of each own particle (the serial solve's candidate
//!    list, grown once), the serial solve on own + halo in key order (so each list holds the
//!    serial candidates in the serial order), and a second round, with a halo of twice the
//!    support of the solution, for the particles whose h grew past 1.7 h_start (their list may
//!    have grown twice).
//! 3. **The symmetric halo** (`distributed`, step 3) for the new h, and one tree over own + halo
//!    in key order: the density with ∇·v and |∇×v| (gather-scatter) or ∇·v and |∇×v| (grad-h),
//!    the equation of state, the Balsara factors and the forces run on it as in the serial step,
//!    each column of the halo sent again by its owner once the owner knows it
//!    (`HaloSet::refresh`). Every pair sum depends only on the particle's neighbours and their
//!    keys ([`pairs`](crate::pairs)), so each own particle gets the serial bits.
//! 4. **Gravity**: the distributed tree ([`BarnesHut::compute_distributed`]) or direct sum
//!    ([`DirectSum::accelerations_distributed`], on contiguous runs of original indices); the
//!    results go back to the particles' owners by a rendezvous on original indices (`route`).
//!
//! Kicks, drifts and the checks are per particle. The time step is a minimum over the ranks
//! (exact). The totals of `energy.csv` are exact sums ([`ExactSum`]), merged over the ranks, so
//! they do not depend on the split. Rank 0 writes every file: it gathers the whole state at
//! outputs (and, with self-gravity, the cores' particles at every step for the remnant tracker),
//! in original order, and the serial writers run on it.
//!
//! Checkpoints: rank 0 gathers the state a serial checkpoint holds (every particle, its signal
//! speed, pressure and entropy, the floor's counters summed over the ranks) and writes the serial
//! file, so a checkpoint resumes on any number of ranks ([`RankSimulation::restore`] scatters it
//! again). The decisions to write one (the interval, by rank 0's clock) and to stop (a signal on
//! any rank) are taken by all ranks together, at the same step.
//!
//! Periodic boxes: the periodic images of the serial halo
//! ([`halo`](crate::halo)) are halo particles too. Each rank makes the images of its own
//! particles within the serial margin (the same margin: its start and its rounds from global
//! maxima), numbers them as the serial halo does (N + the images of all particles of smaller
//! index, an exclusive prefix sum over original indices, `exclusive_prefix`), and the
//! decomposition runs over particles and images together, as the serial tree does. Only the
//! particles are solved for h; every column of an image (h, ρ, P, c, the Balsara factor) is its
//! particle's, fetched by a rendezvous on original indices (`fill_images`). The grad-h
//! formulation takes the serial margin rounds too (a margin from h grown by 10 %, a
//! wider one when a solved h outgrows it, solved again from that h).
//!
//! Memory per rank: its own particles and halos, the top of the tree, the published boxes, and
//! with the tree gravity its local essential tree. Rank 0 holds in addition the whole state for
//! the writers (the input and output arrays, as a reader and writer of files must).

use crate::boundary::{first_margin_of, ghosts_into, padded, PeriodicBox};
use crate::comm::{Communicator, Plain};
use crate::distributed::{
    by_original_index, decompose, extended, gather_records, own_order, radius_halo, solve_exact_h,
    symmetric_halo, Clock, HaloSet, Layout, RankStats, Share,
};
use crate::eos::pressure_and_sound_speed_with_mu;
use crate::error::{Error, Result};
use crate::exact_sum::ExactSum;
use crate::gradh::{eta_for_neighbours, solve_within, GradHOutput, GradHWorkspace, LIST_GROWTH};
use crate::gravity::{BarnesHut, DirectSum, Softening, SolverKind};
use crate::halo::{face_distance, MARGIN_GROWTH, MAX_ROUNDS};
use crate::hydro::{
    balsara_factors, density_and_velocity_gradients_in, hydro_forces_in, velocity_gradients_in,
    Formulation, GradHTerms, HydroInput, HydroOutput,
};
use crate::kernel::{KernelChoice, Tabulated, WendlandC4, M4};
use crate::math::Aabb;
use crate::math::{norm, Vec3};
use crate::pairs::Workspace;
use crate::params::RunParameters;
use crate::params::SmoothingMode;
use crate::particles::Particles;
use crate::simulation::{
    allowed_step, diverged_at, kick, kick_drift, non_finite, run_loop, start_outputs,
    CheckpointPlan, DiagnosticSums, Diagnostics, Evolution, LoopControl, LoopState, Physics,
    Relaxation, RunOptions, RunState, RunSummary,
};
use crate::smoothing::{check_neighbour_number, starcrash_update};
use crate::tree::{Tree, DEFAULT_LEAF_SIZE};

/// The state of a particle beside its position, mass and h, as it travels between ranks.
#[derive(Clone, Copy, Debug, Default)]
#[repr(C)]
struct State {
    velocity: Vec3,
    acceleration: Vec3,
    v_pred: Vec3,
    u: f64,
    du: f64,
    u_pred: f64,
    density: f64,
    potential: f64,
    mu: f64,
    divergence: f64,
    entropy: f64,
    signal_speed: f64,
    pressure: f64,
    given_density: f64,
    star: i32,
    count: u32,
}

// SAFETY: `repr(C)` of twenty f64 (three [f64; 3] and eleven) then an i32 and a u32: 168 bytes,
// every field aligned at its offset, no padding; every bit pattern is a value of each field.
unsafe impl Plain for State {}
const _: () = assert!(std::mem::size_of::<State>() == 168);

/// A particle's state with the original index of the particle it is an image of ([`REAL`] for
/// a particle).
#[derive(Clone, Copy, Debug, Default)]
#[repr(C)]
struct Imaged {
    state: State,
    source: u64,
}

// SAFETY: `repr(C)` of a `State` (168 bytes, 8-aligned, no padding) and a u64: 176 bytes, no
// padding; every bit pattern is a value of each field.
unsafe impl Plain for Imaged {}
const _: () = assert!(std::mem::size_of::<Imaged>() == 176);

/// A particle's record on its way to rank 0 (original index, position, mass, h, state).
#[derive(Clone, Copy, Debug, Default)]
#[repr(C)]
struct Record {
    index: u64,
    position: Vec3,
    mass: f64,
    h: f64,
    state: State,
}

// SAFETY: `repr(C)` of a u64, five f64 and a `State` (8-aligned, no padding): 216 bytes, no
// padding; every bit pattern is a value of each field.
unsafe impl Plain for Record {}
const _: () = assert!(std::mem::size_of::<Record>() == 216);

/// What a rank did in its last rate evaluation (`-v` under MPI).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RankStepStats {
    /// Decomposition, halos, density: as for [`distributed_density`](crate::distributed::distributed_density).
    pub sph: RankStats,
    /// Halo particles of the grad-h solve (both rounds).
    pub gradh_halo: usize,
    /// Nodes of other ranks in the local essential tree of the gravity (tree code).
    pub gravity_nodes: usize,
    /// Particles of other ranks in it.
    pub gravity_particles: usize,
    /// Bytes sent by the gravity and its routing.
    pub gravity_bytes: u64,
    /// Seconds of the gravity, wall.
    pub gravity_seconds: f64,
}

/// What a rank did over a whole run (`-v` under MPI): the sizes of its last rate evaluation, and
/// the traffic and times of all of them.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RankRunStats {
    /// Own particles in the last evaluation.
    pub own: usize,
    /// Halo particles of its symmetric sums.
    pub halo: usize,
    /// Halo particles of its grad-h solve.
    pub gradh_halo: usize,
    /// Nodes of other ranks in its gravity's local essential tree.
    pub gravity_nodes: usize,
    /// Particles of other ranks in it.
    pub gravity_particles: usize,
    /// Bytes sent, all evaluations.
    pub bytes_sent: u64,
    /// Seconds of local work (SPH), all evaluations.
    pub compute_seconds: f64,
    /// Seconds in collective operations (SPH), all evaluations.
    pub communication_seconds: f64,
    /// Seconds of the gravity, all evaluations.
    pub gravity_seconds: f64,
    /// Seconds of the decompositions (tree top, routing, subtrees rebuilt), all evaluations.
    pub decomposition_seconds: f64,
    /// Seconds of the smoothing lengths with their halos (exact N_N and grad-h), all evaluations.
    pub smoothing_seconds: f64,
    /// Seconds of the symmetric halo and the passes on it (density or gradients, EOS, Balsara,
    /// forces), all evaluations.
    pub passes_seconds: f64,
    /// Rate evaluations.
    pub evaluations: u64,
}

/// The run on one rank: its own particles (a changing part of the whole set, in the serial tree
/// order after each rate evaluation) and the physics, with the same steps as
/// [`Simulation`](crate::simulation::Simulation). Every method that takes `&mut self` is
/// collective: every rank of the communicator calls it with the same arguments.
pub struct RankSimulation<'c, C: Communicator> {
    comm: &'c C,
    /// The physics.
    pub physics: Physics,
    /// Particles of the whole set.
    n: usize,
    /// Original indices of the own particles.
    index: Vec<u32>,
    /// The own particles.
    particles: Particles,
    v_pred: Vec<Vec3>,
    u_pred: Vec<f64>,
    entropy: Vec<f64>,
    given_density: Vec<f64>,
    signal_speed: Vec<f64>,
    pressure: Vec<f64>,
    /// Time.
    pub time: f64,
    /// Steps taken.
    pub step: u64,
    floored: u64,
    floor_energy: ExactSum,
    initialised_h: bool,
    /// Whether the entropies of the relaxation are set.
    holding: bool,
    /// What the rank did in the last rate evaluation.
    pub stats: RankStepStats,
    /// What the rank did over the run.
    pub run_stats: RankRunStats,
    pairs: Workspace,
    gradh: GradHWorkspace,
    /// On rank 0, the whole state for the writers (filled by the gathers).
    mirror: Option<Particles>,
}

impl<'c, C: Communicator> RankSimulation<'c, C> {
    /// The run of `particles` (`Some` on rank 0, the whole set; `None` elsewhere), scattered over
    /// the ranks; computes the rates of the initial state as [`Simulation::new`](crate::simulation::Simulation::new) does, with the same checks.
    ///
    /// # Errors
    /// As `Simulation::new` (on every rank); [`Error::InvalidParameter`] naming `box` for periodic
    /// boundaries (not distributed); [`Error::Communication`] from `comm`.
    pub fn new(comm: &'c C, physics: Physics, particles: Option<Particles>) -> Result<Self> {
        let rank0 = comm.rank() == 0;
        let checked = (|| -> Result<()> {
            if particles.is_some() != rank0 {
                return Err(Error::InvalidParameter {
                    name: "particles".into(),
                    message: "rank 0, and only rank 0, must hold the particles".into(),
                });
            }
            if let Some(p) = &particles {
                p.validate_for_run()?;
                if let Some(b) = &physics.boundary {
                    b.check_inside(&p.position)?;
                }
                check_neighbour_number(physics.neighbours, p.len())?;
            }
            Ok(())
        })();
        let mut bad = [u64::from(checked.is_err())];
        comm.all_reduce_sum_u64(&mut bad)?;
        checked?;
        if bad[0] > 0 {
            return Err(Error::InvalidParameter {
                name: "particles".into(),
                message: "rank 0 could not start the run".into(),
            });
        }
        let got = scatter(comm, particles.as_ref(), |_, _| {})?;
        drop(particles);
        let mut sim = RankSimulation::of_records(comm, physics, &got)?;
        if let Some(Relaxation { gamma, .. }) = sim.physics.relaxation {
            // A first pass for the SPH density where the input has none (as the serial run).
            let mut missing = [u64::from(sim.given_density.iter().any(|&rho| !(rho > 0.0)))];
            comm.all_reduce_sum_u64(&mut missing)?;
            if missing[0] > 0 {
                sim.compute_rates()?;
            }
            let p = &sim.particles;
            sim.entropy = (0..p.len())
                .map(|i| {
                    let given = sim.given_density[i];
                    let rho = if given > 0.0 && given.is_finite() {
                        given
                    } else {
                        p.density[i]
                    };
                    (gamma - 1.0) * p.internal_energy[i] / rho.powf(gamma - 1.0)
                })
                .collect();
            sim.holding = true;
        }
        sim.compute_rates()?;
        Ok(sim)
    }

    /// The run of a checkpoint `c` (`Some` on rank 0, `None` elsewhere) of a run with physics
    /// `physics`, ready for its next step, as
    /// [`Simulation::restore`](crate::simulation::Simulation::restore) makes it in one process:
    /// the particles scattered with their rates, signal speeds, pressures and entropies as they
    /// were (nothing is recomputed), the time, the step and the floor's counters. A checkpoint
    /// of a serial run and one of a run on any number of ranks are the same.
    ///
    /// # Errors
    /// As `Simulation::restore` (on every rank); [`Error::Communication`] from `comm`.
    pub fn restore(
        comm: &'c C,
        physics: Physics,
        c: Option<&crate::checkpoint::Checkpoint<'_>>,
    ) -> Result<Self> {
        let rank0 = comm.rank() == 0;
        let checked = (|| -> Result<()> {
            if c.is_some() != rank0 {
                return Err(Error::InvalidParameter {
                    name: "checkpoint".into(),
                    message: "rank 0, and only rank 0, must hold the checkpoint".into(),
                });
            }
            if let Some(c) = c {
                let p = &c.particles;
                p.check_lengths()?;
                let n = p.len();
                crate::error::check_lengths(
                    n,
                    &[
                        ("signal_speed", c.signal_speed.len()),
                        ("pressure", c.pressure.len()),
                    ],
                )?;
                if physics.relaxation.is_some() {
                    crate::error::check_lengths(n, &[("entropy", c.entropy.len())])?;
                }
                check_neighbour_number(physics.neighbours, n)?;
            }
            Ok(())
        })();
        let mut bad = [u64::from(checked.is_err())];
        comm.all_reduce_sum_u64(&mut bad)?;
        checked?;
        if bad[0] > 0 {
            return Err(Error::InvalidParameter {
                name: "checkpoint".into(),
                message: "rank 0 could not restore the run".into(),
            });
        }
        let relaxing = physics.relaxation.is_some();
        let got = scatter(comm, c.map(|c| c.particles.as_ref()), |i, s| {
            if let Some(c) = c {
                s.signal_speed = c.signal_speed[i];
                s.pressure = c.pressure[i];
                if relaxing {
                    s.entropy = c.entropy[i];
                }
            }
        })?;
        let mut sim = RankSimulation::of_records(comm, physics, &got)?;
        let mut send = vec![Vec::new(); comm.size()];
        if let Some(c) = c {
            send = vec![vec![c.step, c.time.to_bits()]; comm.size()];
            sim.floored = c.floored;
            sim.floor_energy = c.floor_sum.clone();
        }
        let words = comm
            .all_to_all(send)?
            .into_iter()
            .next()
            .unwrap_or_default();
        let [step, time] = words[..] else {
            return Err(Error::Communication {
                message: format!("restore: {} words of step and time for 2", words.len()),
            });
        };
        sim.step = step;
        sim.time = f64::from_bits(time);
        sim.initialised_h = true;
        sim.holding = relaxing;
        if !relaxing {
            sim.entropy.clear();
        }
        Ok(sim)
    }

    /// A rank's run of the records `got`, before any rate evaluation.
    fn of_records(comm: &'c C, physics: Physics, got: &[Record]) -> Result<Self> {
        let mut total = [got.len() as u64];
        comm.all_reduce_sum_u64(&mut total)?;
        let mut sim = RankSimulation {
            comm,
            physics,
            n: total[0] as usize,
            index: Vec::new(),
            particles: Particles::new(),
            v_pred: Vec::new(),
            u_pred: Vec::new(),
            entropy: Vec::new(),
            given_density: Vec::new(),
            signal_speed: Vec::new(),
            pressure: Vec::new(),
            time: 0.0,
            step: 0,
            floored: 0,
            floor_energy: ExactSum::default(),
            initialised_h: false,
            holding: false,
            stats: RankStepStats::default(),
            run_stats: RankRunStats::default(),
            pairs: Workspace::new(),
            gradh: GradHWorkspace::default(),
            mirror: None,
        };
        sim.unpack(got);
        Ok(sim)
    }

    /// Particles of the whole set.
    pub fn total_particles(&self) -> usize {
        self.n
    }

    /// Own particles.
    pub fn own_particles(&self) -> usize {
        self.index.len()
    }

    /// The cost of each own particle for the decomposition ([`cost_of`]).
    fn weights(&self) -> Vec<u64> {
        self.particles
            .neighbour_count
            .iter()
            .map(|&c| cost_of(c))
            .collect()
    }

    /// The records of the own particles.
    fn pack(&self) -> (Share, Vec<State>) {
        let p = &self.particles;
        let m = p.len();
        let share = Share {
            positions: p.position.clone(),
            masses: p.mass.clone(),
            smoothing_length: p.smoothing_length.clone(),
            indices: self.index.clone(),
        };
        let states = (0..m)
            .map(|i| State {
                velocity: p.velocity[i],
                acceleration: p.acceleration[i],
                v_pred: self.v_pred[i],
                u: p.internal_energy[i],
                du: p.internal_energy_rate[i],
                u_pred: self.u_pred[i],
                density: p.density[i],
                potential: p.potential[i],
                mu: p.mean_molecular_weight[i],
                divergence: p.velocity_divergence[i],
                entropy: self.entropy.get(i).copied().unwrap_or(0.0),
                signal_speed: self.signal_speed[i],
                pressure: self.pressure[i],
                given_density: self.given_density.get(i).copied().unwrap_or(0.0),
                star: p.star[i],
                count: p.neighbour_count[i],
            })
            .collect();
        (share, states)
    }

    /// Sets the own particles from records.
    fn unpack(&mut self, records: &[Record]) {
        let layout_like: Vec<(u32, Vec3, f64, f64)> = records
            .iter()
            .map(|r| (r.index as u32, r.position, r.mass, r.h))
            .collect();
        let states: Vec<State> = records.iter().map(|r| r.state).collect();
        self.set_own(
            layout_like.iter().map(|t| t.0).collect(),
            layout_like.iter().map(|t| t.1).collect(),
            layout_like.iter().map(|t| t.2).collect(),
            layout_like.iter().map(|t| t.3).collect(),
            &states,
        );
    }

    fn set_own(
        &mut self,
        index: Vec<u32>,
        position: Vec<Vec3>,
        mass: Vec<f64>,
        h: Vec<f64>,
        states: &[State],
    ) {
        let p = &mut self.particles;
        p.position = position;
        p.mass = mass;
        p.smoothing_length = h;
        refill(&mut p.velocity, states.iter().map(|s| s.velocity));
        refill(&mut p.acceleration, states.iter().map(|s| s.acceleration));
        refill(&mut p.density, states.iter().map(|s| s.density));
        refill(&mut p.internal_energy, states.iter().map(|s| s.u));
        refill(&mut p.internal_energy_rate, states.iter().map(|s| s.du));
        refill(&mut p.potential, states.iter().map(|s| s.potential));
        refill(&mut p.mean_molecular_weight, states.iter().map(|s| s.mu));
        refill(&mut p.star, states.iter().map(|s| s.star));
        refill(
            &mut p.velocity_divergence,
            states.iter().map(|s| s.divergence),
        );
        refill(&mut p.neighbour_count, states.iter().map(|s| s.count));
        refill(&mut self.v_pred, states.iter().map(|s| s.v_pred));
        refill(&mut self.u_pred, states.iter().map(|s| s.u_pred));
        refill(&mut self.entropy, states.iter().map(|s| s.entropy));
        refill(
            &mut self.given_density,
            states.iter().map(|s| s.given_density),
        );
        refill(
            &mut self.signal_speed,
            states.iter().map(|s| s.signal_speed),
        );
        refill(&mut self.pressure, states.iter().map(|s| s.pressure));
        self.index = index;
    }

    /// The time step the current rates allow (the serial rule, minimum over the ranks).
    ///
    /// # Errors
    /// [`Error::Communication`] from `comm`.
    pub fn allowed_dt(&mut self) -> Result<f64> {
        let p = &self.particles;
        let dt = allowed_step(
            &self.physics,
            &p.smoothing_length,
            &self.signal_speed,
            &p.acceleration,
        );
        let mut all = [dt];
        self.comm.all_reduce_min_f64(&mut all)?;
        Ok(all[0])
    }

    /// Totals of the current state (exact sums over all ranks).
    ///
    /// # Errors
    /// [`Error::Communication`] from `comm`.
    pub fn diagnostics(&mut self) -> Result<Diagnostics> {
        let p = &self.particles;
        let mut sums = DiagnosticSums::default();
        for i in 0..p.len() {
            sums.add(
                p.mass[i],
                &p.position[i],
                &p.velocity[i],
                p.internal_energy[i],
                p.potential[i],
            );
        }
        let words = sums.to_words();
        let all = self.comm.all_to_all(vec![words; self.comm.size()])?;
        let mut total = DiagnosticSums::default();
        for w in &all {
            total.merge(&DiagnosticSums::from_words(w)?);
        }
        Ok(total.finish(self.time))
    }

    /// The kicks that met the floor u = 0 and the energy they created, over all ranks.
    ///
    /// # Errors
    /// [`Error::Communication`] from `comm`.
    pub fn floored(&mut self) -> Result<(u64, f64)> {
        let mut count = [self.floored];
        self.comm.all_reduce_sum_u64(&mut count)?;
        let words = self.floor_energy.to_words();
        let all = self.comm.all_to_all(vec![words; self.comm.size()])?;
        let mut total = ExactSum::default();
        for w in &all {
            total.merge(&ExactSum::from_words(w)?);
        }
        Ok((count[0], total.value()))
    }

    /// Advances by one kick-drift-kick step of `dt`, as
    /// [`Simulation::advance`](crate::simulation::Simulation::advance).
    ///
    /// # Errors
    /// As `Simulation::advance`, on the rank holding the particle (by original index); the others
    /// fail in their next collective operation.
    pub fn advance(&mut self, dt: f64) -> Result<()> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(Error::InvalidParameter {
                name: "dt".into(),
                message: format!(
                    "step {}: time step {dt} is not finite and > 0",
                    self.step + 1
                ),
            });
        }
        let half = 0.5 * dt;
        let mut floors = (self.floored, std::mem::take(&mut self.floor_energy));
        kick_drift(
            &mut self.particles,
            dt,
            self.physics.boundary.as_ref(),
            &mut self.v_pred,
            &mut self.u_pred,
            &mut floors,
        );
        (self.floored, self.floor_energy) = floors;
        self.step += 1;
        self.check_finite()?;
        let step = self.step;
        self.compute_rates().map_err(diverged_at(step))?;
        let mut floors = (self.floored, std::mem::take(&mut self.floor_energy));
        kick(&mut self.particles, half, &mut floors);
        (self.floored, self.floor_energy) = floors;
        self.time += dt;
        self.check_finite()
    }

    fn check_finite(&self) -> Result<()> {
        let p = &self.particles;
        // The particle of the smallest original index, as the serial check reports it.
        let first = (0..p.len())
            .filter(|&i| non_finite(p, i).is_some())
            .min_by_key(|&i| self.index[i]);
        if let Some(i) = first {
            if let Some((field, value)) = non_finite(p, i) {
                return Err(Error::Diverged {
                    step: self.step,
                    index: self.index[i] as usize,
                    field,
                    value,
                });
            }
        }
        Ok(())
    }

    /// The rates of the current positions with the predicted velocities and energies (module
    /// docs), on the particles' new owners.
    fn compute_rates(&mut self) -> Result<()> {
        match self.physics.kernel {
            KernelChoice::M4 => self.rates(&M4),
            KernelChoice::M4Table => self.rates(&Tabulated::default_for(M4)),
            KernelChoice::WendlandC4 => self.rates(&WendlandC4),
        }
    }

    fn rates<K: Softening>(&mut self, kernel: &K) -> Result<()> {
        let comm = self.comm;
        let grad_h = self.physics.formulation == Formulation::GradH;
        let exact =
            !self.initialised_h || (!grad_h && self.physics.smoothing == SmoothingMode::Exact);
        if !exact && !grad_h {
            starcrash_update(
                &mut self.particles.smoothing_length,
                &self.particles.neighbour_count,
                self.physics.neighbours,
            )
            .map_err(|e| by_original_index(e, &self.index))?;
        }
        let mut clock = Clock::new();
        let support = kernel.support();
        let smoothing_start = std::time::Instant::now();
        let periodic = self.physics.boundary.filter(|b| b.any_periodic());
        // Grad-h in a periodic box: the halo's margin from h grown by the allowed growth of a
        // step, as the serial step's (the solve starts from the unscaled h).
        let scale = if grad_h && !exact { MARGIN_GROWTH } else { 1.0 };
        let (mut layout, mut states, mut source, mut margin) = match &periodic {
            None => {
                let (share, states) = self.pack();
                let weights = self.weights();
                let (mut layout, states) = decompose(
                    comm,
                    &mut clock,
                    &share,
                    &states,
                    Some(&weights),
                    DEFAULT_LEAF_SIZE,
                )?;
                if exact {
                    solve_exact_h(
                        comm,
                        &mut clock,
                        &mut layout,
                        self.physics.neighbours,
                        support,
                        None,
                    )?;
                }
                (layout, states, Vec::new(), 0.0)
            }
            Some(b) => {
                let (share, states) = self.pack();
                self.periodic_layout(b, &mut clock, exact, support, share, states, scale)?
            }
        };
        let n_real = self.n;
        let mut omega = Vec::new();
        let mut zeta = Vec::new();
        let mut gradh_density = Vec::new();
        let mut gradh_count = Vec::new();
        let mut gradh_halo = 0;
        let mut rounds = 0;
        if grad_h {
            loop {
                rounds += 1;
                let real: Vec<usize> = (0..layout.len())
                    .filter(|&i| source.get(i).is_none_or(|&s| s == REAL))
                    .collect();
                let (h, rho, om, ze, count, halo_len) =
                    self.grad_h_stage(kernel, &mut clock, &layout, &real)?;
                gradh_halo += halo_len;
                layout.own.h = h;
                gradh_density = rho;
                omega = om;
                zeta = ze;
                gradh_count = count;
                let Some(b) = &periodic else { break };
                // The images' columns from their particles; then the serial check of the margin.
                let index = layout.own.index.clone();
                for column in [&mut layout.own.h, &mut gradh_density, &mut omega, &mut zeta] {
                    fill_images(comm, &mut clock, n_real, &index, &source, column)?;
                }
                fill_images(comm, &mut clock, n_real, &index, &source, &mut gradh_count)?;
                let mut sizes = [
                    real.iter().map(|&i| layout.own.h[i]).fold(0.0, f64::max),
                    (layout.len() - real.len()) as f64,
                ];
                comm.all_reduce_max_f64(&mut sizes)?;
                if sizes[1] == 0.0 || support * sizes[0] <= margin {
                    break;
                }
                if rounds >= MAX_ROUNDS {
                    return Err(Error::InvalidParameter {
                        name: "box".into(),
                        message: format!(
                            "the ghost margin {margin} did not reach the grad-h support {} after \
                         {MAX_ROUNDS} rounds",
                            support * sizes[0]
                        ),
                    });
                }
                // The margin fell short of a grown h: a wider halo, solved again from this h.
                let share = Share {
                    positions: real.iter().map(|&i| layout.own.position[i]).collect(),
                    masses: real.iter().map(|&i| layout.own.mass[i]).collect(),
                    smoothing_length: real.iter().map(|&i| layout.own.h[i]).collect(),
                    indices: real.iter().map(|&i| layout.own.index[i]).collect(),
                };
                let kept: Vec<State> = real.iter().map(|&i| states[i]).collect();
                (layout, states, source, margin) = self.periodic_layout(
                    b,
                    &mut clock,
                    false,
                    support,
                    share,
                    kept,
                    MARGIN_GROWTH,
                )?;
            }
        }
        let states = states;
        let source = source;
        // Fills the entries of the own periodic images from their sources (a no-op without them).
        let fill = |clock: &mut Clock, index: &[u32], values: &mut [f64]| -> Result<()> {
            if periodic.is_none() {
                return Ok(());
            }
            fill_images(comm, clock, n_real, index, &source, values)
        };
        let m = layout.len();
        let (n, depth) = (layout.n, layout.depth);
        let smoothing_seconds = smoothing_start.elapsed().as_secs_f64();
        let passes_start = std::time::Instant::now();
        // The symmetric halo and one tree over own + halo, in key order.
        let halo = symmetric_halo(comm, &mut clock, &layout, support)?;
        clock.stats.halo = halo.len();
        let own = &layout.own;
        let e = m + halo.len();
        let (positions, keys) = extended(own, &halo.particles, None);
        let mut tree = if m > 0 {
            Some(Tree::build_keyed_in_leaves(&positions, &keys, n, depth)?)
        } else {
            None
        };
        let mass: Vec<f64> = own
            .mass
            .iter()
            .copied()
            .chain(halo.particles.iter().map(|c| c.mass))
            .collect();
        let h: Vec<f64> = own
            .h
            .iter()
            .copied()
            .chain(halo.particles.iter().map(|c| c.h))
            .collect();
        let v_pred: Vec<Vec3> = states.iter().map(|s| s.v_pred).collect();
        let velocity = extend(&v_pred, halo.refresh(comm, &mut clock, &v_pred)?);
        let index = own.index.clone();
        let own_err = |e: Error| by_original_index(e, &index);
        let mut density = vec![0.0; e];
        let mut count = vec![0u32; e];
        let mut divergence = vec![0.0; e];
        let mut curl = vec![0.0; e];
        if grad_h {
            density = extend(
                &gradh_density,
                halo.refresh(comm, &mut clock, &gradh_density)?,
            );
            count[..m].copy_from_slice(&gradh_count);
            omega = extend(&omega, halo.refresh(comm, &mut clock, &omega)?);
            if g_present(&self.physics) {
                zeta = extend(&zeta, halo.refresh(comm, &mut clock, &zeta)?);
            } else {
                zeta.clear();
            }
            if let Some(tree) = tree.as_mut() {
                velocity_gradients_in(
                    &mut self.pairs,
                    kernel,
                    tree,
                    &mass,
                    &h,
                    &density,
                    &velocity,
                    &mut divergence,
                    &mut curl,
                )
                .map_err(own_err)?;
            }
        } else if let Some(tree) = tree.as_mut() {
            density_and_velocity_gradients_in(
                &mut self.pairs,
                kernel,
                tree,
                &mass,
                &h,
                &velocity,
                &mut density,
                &mut count,
                &mut divergence,
                &mut curl,
            )
            .map_err(own_err)?;
        }
        if !grad_h {
            let mut own_density = density[..m].to_vec();
            fill(&mut clock, &index, &mut own_density)?;
            density = extend(&own_density, halo.refresh(comm, &mut clock, &own_density)?);
        }
        // Relaxation: u on each particle's entropy at the new density.
        let mut u: Vec<f64> = states.iter().map(|s| s.u_pred).collect();
        let mut internal_energy: Vec<f64> = states.iter().map(|s| s.u).collect();
        let entropy: Vec<f64> = states.iter().map(|s| s.entropy).collect();
        if let (Some(Relaxation { gamma, .. }), true) = (self.physics.relaxation, self.holding) {
            for i in 0..m {
                let held = entropy[i] * density[i].powf(gamma - 1.0) / (gamma - 1.0);
                u[i] = held;
                internal_energy[i] = held;
            }
        }
        let mut pressure = vec![0.0; m];
        let mut sound_speed = vec![0.0; m];
        let mu: Vec<f64> = states.iter().map(|s| s.mu).collect();
        pressure_and_sound_speed_with_mu(
            self.physics.eos.as_ref(),
            &density[..m],
            &u,
            &mu,
            &mut pressure,
            &mut sound_speed,
        )
        .map_err(own_err)?;
        let mut balsara = vec![1.0; m];
        if self.physics.viscosity.uses_balsara() {
            balsara_factors(
                &divergence[..m],
                &curl[..m],
                &sound_speed,
                &own.h,
                &mut balsara,
            )
            .map_err(own_err)?;
        }
        fill(&mut clock, &index, &mut pressure)?;
        fill(&mut clock, &index, &mut sound_speed)?;
        fill(&mut clock, &index, &mut balsara)?;
        let pressure_e = extend(&pressure, halo.refresh(comm, &mut clock, &pressure)?);
        let sound_e = extend(&sound_speed, halo.refresh(comm, &mut clock, &sound_speed)?);
        let balsara_e = extend(&balsara, halo.refresh(comm, &mut clock, &balsara)?);
        let mut acceleration = vec![[0.0; 3]; e];
        let mut energy_rate = vec![0.0; e];
        let mut signal_speed = vec![0.0; e];
        if let Some(tree) = tree.as_mut() {
            let terms = grad_h.then(|| GradHTerms {
                omega: &omega,
                gravity: &zeta,
            });
            let input = HydroInput::new(
                &mass,
                &h,
                &density,
                &velocity,
                &pressure_e,
                &sound_e,
                &balsara_e,
            )
            .with_grad_h(terms)
            .with_energy_equation(self.physics.energy_equation);
            let mut out = HydroOutput {
                acceleration: &mut acceleration,
                internal_energy_rate: &mut energy_rate,
                max_signal_speed: &mut signal_speed,
            };
            hydro_forces_in(
                &mut self.pairs,
                kernel,
                tree,
                &input,
                self.physics.viscosity,
                &mut out,
            )
            .map_err(own_err)?;
        }
        drop(tree);
        clock.computed();
        let passes_seconds = passes_start.elapsed().as_secs_f64();
        let mut gravity_stats = (0, 0, 0u64, 0.0);
        let mut potential: Vec<f64> = states.iter().map(|s| s.potential).collect();
        if let Some(g) = &self.physics.gravity {
            let t0 = std::time::Instant::now();
            let (acc, pot, st) = self.gravity(g, &layout, kernel)?;
            for (a, ag) in acceleration.iter_mut().zip(&acc) {
                for k in 0..3 {
                    a[k] += ag[k];
                }
            }
            potential = pot;
            gravity_stats = (st.0, st.1, st.2, t0.elapsed().as_secs_f64());
        }
        if let Some(Relaxation { damping_time, .. }) = self.physics.relaxation {
            for i in 0..m {
                for k in 0..3 {
                    acceleration[i][k] -= v_pred[i][k] / damping_time;
                }
            }
            energy_rate[..m].fill(0.0);
        }
        crate::particles::check_finite("h", &layout.own.h, "the smoothing-length solve overflowed")
            .map_err(own_err)?;
        // The new own particles: their state with the rates of this evaluation.
        let new_states: Vec<State> = (0..m)
            .map(|i| State {
                acceleration: acceleration[i],
                u: internal_energy[i],
                du: energy_rate[i],
                density: density[i],
                potential: potential[i],
                divergence: divergence[i],
                signal_speed: signal_speed[i],
                pressure: pressure[i],
                count: count[i],
                ..states[i]
            })
            .collect();
        let Layout { own, .. } = layout;
        if periodic.is_some() {
            // The images are dropped; the real particles keep their state.
            let real: Vec<usize> = (0..m).filter(|&i| source[i] == REAL).collect();
            let pick = |v: &[Vec3]| real.iter().map(|&i| v[i]).collect::<Vec<_>>();
            let pick_f = |v: &[f64]| real.iter().map(|&i| v[i]).collect::<Vec<_>>();
            let states: Vec<State> = real.iter().map(|&i| new_states[i]).collect();
            self.set_own(
                real.iter().map(|&i| own.index[i]).collect(),
                pick(&own.position),
                pick_f(&own.mass),
                pick_f(&own.h),
                &states,
            );
        } else {
            self.set_own(own.index, own.position, own.mass, own.h, &new_states);
        }
        self.initialised_h = true;
        let t = &mut self.run_stats;
        t.own = self.index.len();
        t.halo = clock.stats.halo;
        t.gradh_halo = gradh_halo;
        t.gravity_nodes = gravity_stats.0;
        t.gravity_particles = gravity_stats.1;
        t.bytes_sent += clock.stats.bytes_sent + gravity_stats.2;
        t.compute_seconds += clock.stats.compute_seconds;
        t.communication_seconds += clock.stats.communication_seconds;
        t.gravity_seconds += gravity_stats.3;
        t.decomposition_seconds += clock.stats.decomposition_seconds;
        t.smoothing_seconds += smoothing_seconds;
        t.passes_seconds += passes_seconds;
        t.evaluations += 1;
        self.stats = RankStepStats {
            sph: clock.stats,
            gradh_halo,
            gravity_nodes: gravity_stats.0,
            gravity_particles: gravity_stats.1,
            gravity_bytes: gravity_stats.2,
            gravity_seconds: gravity_stats.3,
        };
        Ok(())
    }

    /// The grad-h smoothing lengths of the own particles `real` of `layout` (the others are
    /// periodic images, neighbours only): a halo within 1.5 · [`LIST_GROWTH`] · support · h_start
    /// of each, the serial solve on own + halo in key order, and a second round for those whose
    /// h grew past 1.7 h_start (module docs). Returns h (the others' unchanged), ρ, Ω, G ζ/2 and
    /// N_i of every own particle (zero for the others) and the halo size.
    #[allow(clippy::type_complexity)]
    fn grad_h_stage<K: Softening>(
        &mut self,
        kernel: &K,
        clock: &mut Clock,
        layout: &Layout,
        real: &[usize],
    ) -> Result<(Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>, Vec<u32>, usize)> {
        let comm = self.comm;
        let m = layout.len();
        let support = kernel.support();
        let g = self
            .physics
            .gravity
            .as_ref()
            .map(|g| g.gravitational_constant);
        let eta = eta_for_neighbours(self.physics.neighbours, support);
        let diameter = norm(&layout.bounds.extent());
        let h_start = layout.own.h.clone();
        let radius: Vec<f64> = real
            .iter()
            .map(|&i| 1.5 * LIST_GROWTH * support * h_start[i] * (1.0 + 1e-9))
            .collect();
        let which = (real.len() < m).then_some(real);
        let halo = radius_halo(comm, clock, layout, &radius, Some(real))?;
        let mut halo_len = halo.len();
        let (h1, rho1, om1, ze1, count1) = grad_h_solve(
            kernel,
            &mut self.gradh,
            layout,
            &halo,
            which,
            &h_start,
            eta,
            g,
            diameter,
        )?;
        drop(halo);
        let mut h = h_start.clone();
        let (mut rho, mut om, mut ze, mut count) =
            (vec![0.0; m], vec![0.0; m], vec![0.0; m], vec![0u32; m]);
        for (j, &i) in real.iter().enumerate() {
            h[i] = h1[j];
            rho[i] = rho1[j];
            om[i] = om1[j];
            ze[i] = ze1[j];
            count[i] = count1[j];
        }
        // Particles whose h grew past 1.7 h_start may have grown their list twice: solved
        // again with a halo within twice the support of that h (more than the final list).
        let again: Vec<usize> = (0..real.len())
            .filter(|&j| !(h1[j] <= 1.7 * h_start[real[j]]))
            .collect();
        let mut any = [again.len() as u64];
        clock.sum_u64(comm, &mut any)?;
        if any[0] > 0 {
            let radius: Vec<f64> = again
                .iter()
                .map(|&j| (2.0 * support * h1[j]).max(radius[j]) * (1.0 + 1e-9))
                .collect();
            let again: Vec<usize> = again.iter().map(|&j| real[j]).collect();
            let halo = radius_halo(comm, clock, layout, &radius, Some(&again))?;
            halo_len += halo.len();
            if !again.is_empty() {
                let (h2, rho2, om2, ze2, count2) = grad_h_solve(
                    kernel,
                    &mut self.gradh,
                    layout,
                    &halo,
                    Some(&again),
                    &h_start,
                    eta,
                    g,
                    diameter,
                )?;
                for (j, &i) in again.iter().enumerate() {
                    h[i] = h2[j];
                    rho[i] = rho2[j];
                    om[i] = om2[j];
                    ze[i] = ze2[j];
                    count[i] = count2[j];
                }
            }
        }
        Ok((h, rho, om, ze, count, halo_len))
    }

    /// The layout of a rate evaluation in a periodic box: the own particles and the periodic
    /// images of the serial halo (those within the serial margin, numbered N + g in the serial
    /// order of the images, by particle and then shift) decomposed together as the serial tree
    /// over particles and images, with the exact h of the particles (`exact`) and the serial
    /// margin rounds. Returns the layout, the states, and for each own entry the original index
    /// of its particle if it is an image ([`REAL`] otherwise).
    #[allow(clippy::too_many_arguments, clippy::type_complexity)]
    fn periodic_layout(
        &self,
        b: &PeriodicBox,
        clock: &mut Clock,
        exact: bool,
        support: f64,
        mut share: Share,
        mut states: Vec<State>,
        scale: f64,
    ) -> Result<(Layout, Vec<State>, Vec<u32>, f64)> {
        let comm = self.comm;
        let (n, neighbours) = (self.n, self.physics.neighbours);
        b.check_inside(&share.positions)
            .map_err(|e| by_original_index(e, &share.indices))?;
        let shortest = b.shortest_periodic_length();
        // The serial halo's first margin (halo::Neighbours::build).
        let mut h_max = [share.smoothing_length.iter().copied().fold(0.0, f64::max)];
        comm.all_reduce_max_f64(&mut h_max)?;
        let h_max = h_max[0];
        let mut margin = if !exact {
            padded(support * (h_max * scale))
        } else {
            let m = if self.initialised_h && h_max.is_finite() && h_max > 0.0 {
                padded(MARGIN_GROWTH * support * h_max)
            } else {
                let mut extent = Aabb::EMPTY;
                for p in &share.positions {
                    extent.grow(p);
                }
                comm.all_reduce_min_f64(&mut extent.lo)?;
                comm.all_reduce_max_f64(&mut extent.hi)?;
                first_margin_of(b, &extent, n, neighbours)
            };
            m.min(0.5 * shortest)
        };
        let mut rounds = 0;
        loop {
            rounds += 1;
            let (mut src, mut shift) = (Vec::new(), Vec::new());
            ghosts_into(&share.positions, b, margin, &mut src, &mut shift)?;
            let mut counts = vec![0u64; share.len()];
            for &s in &src {
                counts[s as usize] += 1;
            }
            let offsets = exclusive_prefix(comm, clock, n, &share.indices, &counts)?;
            let mut ext = share.clone();
            let mut payload: Vec<Imaged> = states
                .iter()
                .map(|&state| Imaged {
                    state,
                    source: u64::from(REAL),
                })
                .collect();
            let mut next = vec![0u64; share.len()];
            for (&s, d) in src.iter().zip(&shift) {
                let s = s as usize;
                let p = share.positions[s];
                ext.positions.push([p[0] + d[0], p[1] + d[1], p[2] + d[2]]);
                ext.masses.push(share.masses[s]);
                ext.smoothing_length.push(share.smoothing_length[s]);
                let g = n as u64 + offsets[s] + next[s];
                next[s] += 1;
                ext.indices
                    .push(u32::try_from(g).map_err(|_| Error::InvalidParameter {
                        name: "particles".into(),
                        message: format!("{g} particles and periodic images: more than 2³² − 1"),
                    })?);
                payload.push(Imaged {
                    state: states[s],
                    source: u64::from(share.indices[s]),
                });
            }
            let weights: Vec<u64> = payload.iter().map(|p| cost_of(p.state.count)).collect();
            let (mut layout, got) = decompose(
                comm,
                clock,
                &ext,
                &payload,
                Some(&weights),
                DEFAULT_LEAF_SIZE,
            )?;
            drop(ext);
            let source: Vec<u32> = got.iter().map(|g| g.source as u32).collect();
            let got: Vec<State> = got.iter().map(|g| g.state).collect();
            if !exact {
                return Ok((layout, got, source, margin));
            }
            let real: Vec<usize> = (0..layout.len()).filter(|&i| source[i] == REAL).collect();
            let reach = solve_exact_h(comm, clock, &mut layout, neighbours, support, Some(&real))?;
            let index = layout.own.index.clone();
            fill_images(comm, clock, n, &index, &source, &mut layout.own.h)?;
            // The serial check of the margin (halo::needed_margin): it must hold the supports and,
            // near a face, the (N_N + 1)-th nearest image.
            let own = &layout.own;
            let mut need = [real.iter().map(|&i| own.h[i]).fold(0.0, f64::max), 0.0];
            for &i in &real {
                let r = 2.0 * support * own.h[i];
                if r <= margin || face_distance(b, &own.position[i]) >= r {
                    continue;
                }
                if reach[i] > margin {
                    need[1] = need[1].max(reach[i]);
                }
            }
            comm.all_reduce_max_f64(&mut need)?;
            let needed = (support * need[0]).max(need[1]);
            if needed <= margin {
                return Ok((layout, got, source, margin));
            }
            margin = padded(needed);
            if margin >= shortest {
                return Err(Error::InvalidParameter {
                    name: "box".into(),
                    message: format!(
                        "the shortest periodic edge (L = {shortest}) is not larger than the \
                         neighbour radius {margin} that N_N = {neighbours} needs: one layer of \
                         periodic images cannot hold every neighbour; use a larger box or a \
                         smaller N_N"
                    ),
                });
            }
            if rounds >= MAX_ROUNDS {
                return Err(Error::InvalidParameter {
                    name: "box".into(),
                    message: format!(
                        "the ghost margin did not settle after {MAX_ROUNDS} rounds (last {margin})"
                    ),
                });
            }
            // Again from the particles as they are now spread (their exact h solved).
            share = Share {
                positions: real.iter().map(|&i| own.position[i]).collect(),
                masses: real.iter().map(|&i| own.mass[i]).collect(),
                smoothing_length: real.iter().map(|&i| own.h[i]).collect(),
                indices: real.iter().map(|&i| own.index[i]).collect(),
            };
            states = real.iter().map(|&i| got[i]).collect();
        }
    }

    /// Self-gravity of the own particles of `layout`: accelerations, potentials and (remote
    /// nodes, remote particles, bytes).
    #[allow(clippy::type_complexity)]
    fn gravity<K: Softening>(
        &self,
        g: &crate::gravity::GravityOptions,
        layout: &Layout,
        _kernel: &K,
    ) -> Result<(Vec<Vec3>, Vec<f64>, (usize, usize, u64))> {
        let comm = self.comm;
        let own = &layout.own;
        let mut clock = Clock::new();
        let (indices, acc, pot, nodes, parts, bytes) = match g.solver {
            SolverKind::Tree => {
                let r = match g.kernel {
                    KernelChoice::M4 | KernelChoice::M4Table => {
                        BarnesHut::new(M4, g.gravitational_constant, g.opening_angle)
                            .compute_distributed(comm, &own.position, &own.mass, &own.h, &own.index)
                    }
                    KernelChoice::WendlandC4 => {
                        BarnesHut::new(WendlandC4, g.gravitational_constant, g.opening_angle)
                            .compute_distributed(comm, &own.position, &own.mass, &own.h, &own.index)
                    }
                }?;
                let st = r.stats;
                (
                    r.indices,
                    r.acceleration,
                    r.potential,
                    st.remote_nodes,
                    st.remote_particles,
                    st.bytes_sent,
                )
            }
            SolverKind::Direct => {
                // Contiguous runs of original indices, rank by rank, for the direct sum.
                let x = route_to_blocks(comm, &mut clock, layout.n, &own.index, &own.position)?;
                let m = route_to_blocks(comm, &mut clock, layout.n, &own.index, &own.mass)?;
                let h = route_to_blocks(comm, &mut clock, layout.n, &own.index, &own.h)?;
                let (first, last) = block(comm.rank(), comm.size(), layout.n);
                let mut acc = vec![[0.0; 3]; last - first];
                let mut pot = vec![0.0; last - first];
                match g.kernel {
                    KernelChoice::M4 | KernelChoice::M4Table => {
                        DirectSum::new(M4, g.gravitational_constant)
                            .accelerations_distributed(comm, first, &x, &m, &h, &mut acc, &mut pot)
                    }
                    KernelChoice::WendlandC4 => {
                        DirectSum::new(WendlandC4, g.gravitational_constant)
                            .accelerations_distributed(comm, first, &x, &m, &h, &mut acc, &mut pot)
                    }
                }?;
                let indices = (first as u32..last as u32).collect();
                (indices, acc, pot, 0, 0, 0)
            }
        };
        const CAUSE: &str = "kernel-softened gravity of this particle set overflowed";
        crate::particles::check_finite_vectors(["ax", "ay", "az"], &acc, CAUSE)
            .and_then(|_| crate::particles::check_finite("phi", &pot, CAUSE))
            .map_err(|e| by_original_index(e, &indices))?;
        let acc = route(comm, &mut clock, layout.n, &indices, &acc, &own.index)?;
        let pot = route(comm, &mut clock, layout.n, &indices, &pot, &own.index)?;
        Ok((acc, pot, (nodes, parts, bytes + clock.stats.bytes_sent)))
    }

    /// On rank 0, what a checkpoint holds of the whole state, in original order (the same as a
    /// serial run's at this step); `None` elsewhere. Collective.
    fn checkpoint_state(&mut self) -> Result<Option<RunState<'static>>> {
        use std::borrow::Cow;
        let m = self.index.len();
        let mut values = Vec::with_capacity(m);
        for i in 0..m {
            values.push([
                u64::from(self.index[i]),
                self.signal_speed[i].to_bits(),
                self.pressure[i].to_bits(),
                self.entropy.get(i).copied().unwrap_or(0.0).to_bits(),
            ]);
        }
        let mut count = [self.floored];
        self.comm.all_reduce_sum_u64(&mut count)?;
        let words = self.floor_energy.to_words();
        let mut send = vec![Vec::new(); self.comm.size()];
        send[0] = words;
        let sums = self.comm.all_to_all(send)?;
        let mut floor_sum = ExactSum::default();
        for w in &sums {
            if self.comm.rank() == 0 {
                floor_sum.merge(&ExactSum::from_words(w)?);
            }
        }
        let mut send = vec![Vec::new(); self.comm.size()];
        send[0] = values;
        let got = self.comm.all_to_all(send)?;
        let (step, time, n) = (self.step, self.time, self.n);
        let relaxing = self.holding;
        let Some(p) = self.gather_only(None)? else {
            return Ok(None);
        };
        let (mut signal_speed, mut pressure) = (vec![0.0; n], vec![0.0; n]);
        let mut entropy = vec![0.0; if relaxing { n } else { 0 }];
        for &[i, v, pr, a] in got.iter().flatten() {
            let i = i as usize;
            let [v, pr, a] = [v, pr, a].map(f64::from_bits);
            if i >= n {
                return Err(Error::Communication {
                    message: format!("checkpoint: particle {i} of {n}"),
                });
            }
            signal_speed[i] = v;
            pressure[i] = pr;
            if relaxing {
                entropy[i] = a;
            }
        }
        Ok(Some(RunState {
            step,
            time,
            floored: count[0],
            floor_sum,
            particles: Cow::Owned(p.clone()),
            signal_speed: Cow::Owned(signal_speed),
            pressure: Cow::Owned(pressure),
            entropy: Cow::Owned(entropy),
            // (A run on ranks has no point masses: they are refused at its start.)
            point_masses: Cow::Owned(crate::point_mass::PointMasses::new()),
            accreted_sum: ExactSum::default(),
        }))
    }

    /// The whole state on rank 0, in original order (`Some` there, `None` elsewhere).
    ///
    /// # Errors
    /// [`Error::Communication`] from `comm`.
    pub fn gather(&mut self) -> Result<Option<Particles>> {
        Ok(self.gather_only(None)?.cloned())
    }

    /// On rank 0, the state of the whole set kept there for the writers (allocated once), whose
    /// particles `members` (sorted original indices, the same on every rank; all particles when
    /// `None`) are now current; `None` on the other ranks.
    fn gather_only(&mut self, members: Option<&[u32]>) -> Result<Option<&Particles>> {
        let p = &self.particles;
        let records: Vec<Record> = (0..p.len())
            .filter(|&i| members.is_none_or(|m| m.binary_search(&self.index[i]).is_ok()))
            .map(|i| Record {
                index: u64::from(self.index[i]),
                position: p.position[i],
                mass: p.mass[i],
                h: p.smoothing_length[i],
                state: State {
                    velocity: p.velocity[i],
                    acceleration: p.acceleration[i],
                    density: p.density[i],
                    u: p.internal_energy[i],
                    du: p.internal_energy_rate[i],
                    potential: p.potential[i],
                    mu: p.mean_molecular_weight[i],
                    star: p.star[i],
                    divergence: p.velocity_divergence[i],
                    count: p.neighbour_count[i],
                    ..Default::default()
                },
            })
            .collect();
        let Some(all) = gather_records(self.comm, records, |r| r.index)? else {
            return Ok(None);
        };
        if members.is_none() && all.len() != self.n {
            return Err(Error::Communication {
                message: format!("gather: {} particles for {}", all.len(), self.n),
            });
        }
        let n = self.n;
        let p = self.mirror.get_or_insert_with(|| Particles::zeroed(n));
        for r in &all {
            let i = r.index as usize;
            if i >= n {
                return Err(Error::Communication {
                    message: format!("gather: particle {i} of {n}"),
                });
            }
            let s = &r.state;
            p.position[i] = r.position;
            p.mass[i] = r.mass;
            p.smoothing_length[i] = r.h;
            p.velocity[i] = s.velocity;
            p.acceleration[i] = s.acceleration;
            p.density[i] = s.density;
            p.internal_energy[i] = s.u;
            p.internal_energy_rate[i] = s.du;
            p.potential[i] = s.potential;
            p.mean_molecular_weight[i] = s.mu;
            p.star[i] = s.star;
            p.velocity_divergence[i] = s.divergence;
            p.neighbour_count[i] = s.count;
        }
        Ok(Some(p))
    }
}

/// Rank 0's particles `p` (`Some` there, `None` elsewhere) in contiguous blocks of original
/// indices to the ranks, each record's state completed by `more(i, state)`; the records a rank
/// receives.
fn scatter<C: Communicator>(
    comm: &C,
    p: Option<&Particles>,
    more: impl Fn(usize, &mut State),
) -> Result<Vec<Record>> {
    let mut send: Vec<Vec<Record>> = vec![Vec::new(); comm.size()];
    if let Some(p) = p {
        let (n, k) = (p.len(), comm.size());
        for (r, out) in send.iter_mut().enumerate() {
            out.extend((r * n / k..(r + 1) * n / k).map(|i| {
                let mut state = State {
                    velocity: p.velocity[i],
                    acceleration: p.acceleration[i],
                    v_pred: p.velocity[i],
                    u: p.internal_energy[i],
                    du: p.internal_energy_rate[i],
                    u_pred: p.internal_energy[i],
                    density: p.density[i],
                    potential: p.potential[i],
                    mu: p.mean_molecular_weight[i],
                    divergence: p.velocity_divergence[i],
                    given_density: p.density[i],
                    star: p.star[i],
                    count: p.neighbour_count[i],
                    ..Default::default()
                };
                more(i, &mut state);
                Record {
                    index: i as u64,
                    position: p.position[i],
                    mass: p.mass[i],
                    h: p.smoothing_length[i],
                    state,
                }
            }));
        }
    }
    Ok(comm.all_to_all(send)?.into_iter().flatten().collect())
}

/// The cost of a particle for the decomposition: its neighbour count of the last evaluation
/// (the pair terms it takes part in) and a fixed part for its own work (kicks, the EOS, its tree
/// walks), [`PARTICLE_COST`] neighbours' worth.
fn cost_of(neighbour_count: u32) -> u64 {
    PARTICLE_COST + u64::from(neighbour_count)
}

/// The fixed part of [`cost_of`], in pair terms.
const PARTICLE_COST: u64 = 16;

/// The `source` entry of a real particle (not a periodic image).
const REAL: u32 = u32::MAX;

/// Sets the entries of `values` (one per own particle of original or image index `index`) of
/// the images (`source[i]` the original index of image i's particle, [`REAL`] for the others)
/// to their particles' values, wherever those are.
fn fill_images<C: Communicator, T: Plain>(
    comm: &C,
    clock: &mut Clock,
    n: usize,
    index: &[u32],
    source: &[u32],
    values: &mut [T],
) -> Result<()> {
    let real: Vec<usize> = (0..index.len()).filter(|&i| source[i] == REAL).collect();
    let images: Vec<usize> = (0..index.len()).filter(|&i| source[i] != REAL).collect();
    let have: Vec<u32> = real.iter().map(|&i| index[i]).collect();
    let have_values: Vec<T> = real.iter().map(|&i| values[i]).collect();
    let want: Vec<u32> = images.iter().map(|&i| source[i]).collect();
    let got = route(comm, clock, n, &have, &have_values, &want)?;
    for (&i, v) in images.iter().zip(got) {
        values[i] = v;
    }
    Ok(())
}

/// For each own particle (original indices `index`, `counts[i]` of something each), the sum of
/// the counts of all particles of smaller original index, over all ranks.
fn exclusive_prefix<C: Communicator>(
    comm: &C,
    clock: &mut Clock,
    n: usize,
    index: &[u32],
    counts: &[u64],
) -> Result<Vec<u64>> {
    let k = comm.size();
    let in_block = route_to_blocks(comm, clock, n, index, counts)?;
    let block_total: u64 = in_block.iter().sum();
    let totals = clock.all_to_all(comm, vec![vec![block_total]; k])?;
    let mut at: u64 = totals
        .iter()
        .take(comm.rank())
        .map(|t| t.first().copied().unwrap_or(0))
        .sum();
    let mut prefix = Vec::with_capacity(in_block.len());
    for c in &in_block {
        prefix.push(at);
        at += c;
    }
    let (first, last) = block(comm.rank(), k, n);
    let block_index: Vec<u32> = (first as u32..last as u32).collect();
    route(comm, clock, n, &block_index, &prefix, index)
}

fn g_present(physics: &Physics) -> bool {
    physics.gravity.is_some()
}

/// Replaces the contents of `v` by `values`, keeping its buffer.
fn refill<T>(v: &mut Vec<T>, values: impl Iterator<Item = T>) {
    v.clear();
    v.extend(values);
}

/// `own` followed by `halo`.
fn extend<T: Copy>(own: &[T], halo: Vec<T>) -> Vec<T> {
    let mut v = Vec::with_capacity(own.len() + halo.len());
    v.extend_from_slice(own);
    v.extend(halo);
    v
}

/// The grad-h solve of the own particles `which` (all when `None`) on own + `halo` in key order:
/// h, ρ, Ω, G ζ/2 and N_i of each, in the order of `which`.
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
fn grad_h_solve<K: Softening>(
    kernel: &K,
    ws: &mut GradHWorkspace,
    layout: &Layout,
    halo: &HaloSet,
    which: Option<&[usize]>,
    h_start: &[f64],
    eta: f64,
    g: Option<f64>,
    diameter: f64,
) -> Result<(Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>, Vec<u32>)> {
    let own = &layout.own;
    let m = own.key.len();
    let solved = which.map_or(m, <[usize]>::len);
    if m == 0 {
        return Ok(Default::default());
    }
    // Own particles in the order of `extended` (those of `which` first).
    let order = own_order(m, which);
    let (positions, keys) = extended(own, &halo.particles, which);
    let tree = Tree::build_keyed_in_leaves(&positions, &keys, layout.n, layout.depth)?;
    let e = positions.len();
    let mass: Vec<f64> = order
        .iter()
        .map(|&i| own.mass[i])
        .chain(halo.particles.iter().map(|c| c.mass))
        .collect();
    let mut h: Vec<f64> = order
        .iter()
        .map(|&i| h_start[i])
        .chain(halo.particles.iter().map(|c| c.h))
        .collect();
    let mut rho = vec![0.0; e];
    let mut omega = vec![0.0; e];
    let mut zeta = if g.is_some() {
        vec![0.0; e]
    } else {
        Vec::new()
    };
    let mut count = vec![0u32; e];
    let index: Vec<u32> = order.iter().map(|&i| own.index[i]).collect();
    solve_within(
        ws,
        kernel,
        &tree,
        &mass,
        eta,
        solved,
        g,
        Some(diameter),
        GradHOutput {
            h: &mut h,
            density: &mut rho,
            omega: &mut omega,
            gravity: &mut zeta,
            count: &mut count,
        },
    )
    .map_err(|e| by_original_index(e, &index))?;
    h.truncate(solved);
    rho.truncate(solved);
    omega.truncate(solved);
    count.truncate(solved);
    if g.is_some() {
        zeta.truncate(solved);
    } else {
        zeta = vec![0.0; solved];
    }
    Ok((h, rho, omega, zeta, count))
}

/// The contiguous run of original indices of rank `r` of `k` for `n` particles (as
/// [`scatter`](crate::distributed::scatter) splits them).
fn block(r: usize, k: usize, n: usize) -> (usize, usize) {
    (r * n / k, (r + 1) * n / k)
}

/// The rank whose [`block`] holds original index `i`.
fn home(i: u32, k: usize, n: usize) -> usize {
    // The largest r with ⌊r n / k⌋ ≤ i, i.e. r < (i + 1) k / n.
    let r = ((i as u64 + 1) * k as u64).div_ceil(n as u64) - 1;
    (r as usize).min(k - 1)
}

/// Values of the particles `indices` (this rank's; the ranks' together each original index at
/// most once) sent to the ranks of their [`block`]s: on each rank, the values of its block in
/// index order.
fn route_to_blocks<C: Communicator, T: Plain>(
    comm: &C,
    clock: &mut Clock,
    n: usize,
    indices: &[u32],
    values: &[T],
) -> Result<Vec<T>> {
    let k = comm.size();
    let mut send_i: Vec<Vec<u32>> = vec![Vec::new(); k];
    let mut send_v: Vec<Vec<T>> = vec![Vec::new(); k];
    for (&i, &v) in indices.iter().zip(values) {
        let r = home(i, k, n);
        send_i[r].push(i);
        send_v[r].push(v);
    }
    let got_i: Vec<u32> = clock
        .all_to_all(comm, send_i)?
        .into_iter()
        .flatten()
        .collect();
    let got_v: Vec<T> = clock
        .all_to_all(comm, send_v)?
        .into_iter()
        .flatten()
        .collect();
    let (first, last) = block(comm.rank(), k, n);
    let mut out: Vec<Option<T>> = vec![None; last - first];
    for (&i, &v) in got_i.iter().zip(&got_v) {
        let slot = (i as usize)
            .checked_sub(first)
            .and_then(|j| out.get_mut(j))
            .ok_or_else(|| Error::Communication {
                message: format!("rank {}: particle {i} outside its block", comm.rank()),
            })?;
        *slot = Some(v);
    }
    out.into_iter()
        .enumerate()
        .map(|(j, v)| {
            v.ok_or_else(|| Error::Communication {
                message: format!("rank {}: particle {} missing", comm.rank(), first + j),
            })
        })
        .collect()
}

/// The values of the particles `want` (original indices), wherever they are: each rank passes
/// the values it has (`have`, `values`; the ranks' together every wanted index) and gets those it
/// wants, in the order of `want`, by a rendezvous on the ranks of their [`block`]s.
fn route<C: Communicator, T: Plain>(
    comm: &C,
    clock: &mut Clock,
    n: usize,
    have: &[u32],
    values: &[T],
    want: &[u32],
) -> Result<Vec<T>> {
    let k = comm.size();
    let at_home = route_to_blocks(comm, clock, n, have, values)?;
    let (first, _) = block(comm.rank(), k, n);
    let mut ask: Vec<Vec<u32>> = vec![Vec::new(); k];
    for &i in want {
        ask[home(i, k, n)].push(i);
    }
    let asked = clock.all_to_all(comm, ask.clone())?;
    let answers: Vec<Vec<T>> = asked
        .iter()
        .map(|list| {
            list.iter()
                .map(|&i| {
                    at_home
                        .get((i as usize).wrapping_sub(first))
                        .copied()
                        .ok_or_else(|| Error::Communication {
                            message: format!("rank {}: asked for particle {i}", comm.rank()),
                        })
                })
                .collect::<Result<Vec<T>>>()
        })
        .collect::<Result<_>>()?;
    let got = clock.all_to_all(comm, answers)?;
    let mut next = vec![0usize; k];
    want.iter()
        .map(|&i| {
            let r = home(i, k, n);
            let v = got[r]
                .get(next[r])
                .copied()
                .ok_or_else(|| Error::Communication {
                    message: format!("rank {}: no answer for particle {i}", comm.rank()),
                });
            next[r] += 1;
            v
        })
        .collect()
}

impl<C: Communicator> Evolution for RankSimulation<'_, C> {
    fn time(&self) -> f64 {
        self.time
    }
    fn steps(&self) -> u64 {
        self.step
    }
    fn physics(&self) -> &Physics {
        &self.physics
    }
    fn allowed_dt(&mut self) -> Result<f64> {
        RankSimulation::allowed_dt(self)
    }
    fn advance(&mut self, dt: f64) -> Result<()> {
        RankSimulation::advance(self, dt)
    }
    fn totals(&mut self) -> Result<Diagnostics> {
        self.diagnostics()
    }
    fn floors(&mut self) -> Result<(u64, f64)> {
        self.floored()
    }
    fn writer_state(
        &mut self,
        members: Option<&[u32]>,
    ) -> Result<Option<std::borrow::Cow<'_, Particles>>> {
        Ok(self.gather_only(members)?.map(std::borrow::Cow::Borrowed))
    }
    fn share_members(&mut self, members: Vec<u32>) -> Result<Vec<u32>> {
        let mut send = vec![Vec::new(); self.comm.size()];
        if self.comm.rank() == 0 {
            send = vec![members; self.comm.size()];
        }
        let got = self.comm.all_to_all(send)?;
        Ok(got.into_iter().next().unwrap_or_default())
    }
    fn any_rank(&mut self, flags: [bool; 2]) -> Result<[bool; 2]> {
        let mut count = flags.map(u64::from);
        self.comm.all_reduce_sum_u64(&mut count)?;
        Ok(count.map(|c| c > 0))
    }
    fn checkpoint_state(&mut self) -> Result<Option<RunState<'_>>> {
        RankSimulation::checkpoint_state(self)
    }
}

/// The error of a distributed run with `n` point masses: not supported yet.
fn point_masses_refused(n: usize) -> Error {
    Error::InvalidParameter {
        name: "point_masses".into(),
        message: format!(
            "{n} point masses: a run on several ranks does not support point masses yet \
             (run it in one process, without --ranks)"
        ),
    }
}

/// [`simulation::run`](crate::simulation::run) on the ranks of `comm`: rank 0 checks the output
/// folder, builds the initial particles and writes every file; the particles and the work are
/// spread over the ranks (module docs). The outputs are byte-identical to the serial run's for
/// any number of ranks. `progress` is called on every rank after each step.
///
/// Collective: every rank calls it with the same arguments.
///
/// # Errors
/// As `simulation::run` (rank 0's set-up and file errors on every rank, as
/// [`Error::InvalidParameter`] naming `particles` on the others); the errors of
/// [`RankSimulation::new`]; [`Error::Communication`] from `comm`.
pub fn run_distributed<C: Communicator>(
    comm: &C,
    params: &RunParameters,
    base: &std::path::Path,
    out_dir: &std::path::Path,
    options: &RunOptions,
    stop: impl Fn() -> bool,
    progress: impl FnMut(f64, u64),
) -> Result<(RunSummary, RankRunStats)> {
    let rank0 = comm.rank() == 0;
    let physics = Physics::from_params(params)?;
    if !params.point_masses.is_empty() {
        return Err(point_masses_refused(params.point_masses.len()));
    }
    // Rank 0 checks the folder and reads the checkpoint, or builds the initial particles.
    let prepared = if rank0 {
        start_outputs(params, base, out_dir, options)
            .and_then(|start| match start.resume {
                Some(c) if !c.point_masses.is_empty() => {
                    Err(point_masses_refused(c.point_masses.len()))
                }
                Some(c) => Ok((start.earlier, Err(c))),
                None => {
                    let (particles, pm) = crate::simulation::initial_state(params, base)?;
                    if !pm.is_empty() {
                        return Err(point_masses_refused(pm.len()));
                    }
                    Ok((start.earlier, Ok(particles)))
                }
            })
            .map(Some)
    } else {
        Ok(None)
    };
    // Rank 0's error stops every rank before the run starts.
    let mut bad = [u64::from(prepared.is_err())];
    comm.all_reduce_sum_u64(&mut bad)?;
    let prepared = prepared?;
    if bad[0] > 0 {
        return Err(Error::InvalidParameter {
            name: "particles".into(),
            message: "rank 0 could not set up the run".into(),
        });
    }
    let (earlier, start) = match prepared {
        Some((e, s)) => (e, Some(s)),
        None => (Vec::new(), None),
    };
    // Whether the run resumes, and the loop's state on every rank.
    let resumed = start.as_ref().map(|s| s.as_ref().err().map(LoopState::of));
    let mut send = vec![Vec::new(); comm.size()];
    if let Some(state) = &resumed {
        let words = state.as_ref().map(LoopState::to_words).unwrap_or_default();
        send = vec![words; comm.size()];
    }
    let words = comm
        .all_to_all(send)?
        .into_iter()
        .next()
        .unwrap_or_default();
    let resume = match resumed {
        Some(state) => state,
        None if words.is_empty() => None,
        None => Some(LoopState::from_words(&words)?),
    };
    let mut sim = match (&resume, start) {
        (Some(_), Some(Err(c))) => RankSimulation::restore(comm, physics, Some(&c))?,
        (Some(_), _) => RankSimulation::restore(comm, physics, None)?,
        (None, Some(Ok(particles))) => RankSimulation::new(comm, physics, Some(particles))?,
        (None, _) => RankSimulation::new(comm, physics, None)?,
    };
    let control = LoopControl {
        stop: &stop,
        checkpoint: CheckpointPlan::of(params, out_dir),
        resume,
    };
    let summary = run_loop(
        &mut sim, rank0, params, out_dir, &earlier, control, progress,
    )?;
    Ok((summary, sim.run_stats))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::comm::run_ranks;

    /// A deterministic pseudo-random split of `0..n` over `k` ranks (every index once).
    fn split(n: usize, k: usize, seed: u64) -> Vec<Vec<u32>> {
        let mut parts = vec![Vec::new(); k];
        let mut x = seed;
        for i in 0..n as u32 {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            parts[(x >> 33) as usize % k].push(i);
        }
        parts
    }

    #[test]
    fn blocks_and_homes_agree() {
        for n in [1usize, 2, 7, 100, 1001] {
            for k in 1..=5 {
                let mut covered = 0;
                for r in 0..k {
                    let (a, b) = block(r, k, n);
                    for i in a..b {
                        assert_eq!(home(i as u32, k, n), r, "n {n} k {k} i {i}");
                    }
                    covered += b - a;
                }
                assert_eq!(covered, n);
            }
        }
    }

    #[test]
    fn route_and_prefix_match_the_obvious_serial_answers() {
        let n = 997;
        for k in 1..=4 {
            let have = split(n, k, 1);
            let want = split(n, k, 2);
            let counts = |i: u32| u64::from(i % 5);
            let out = run_ranks(k, |c| {
                let r = c.rank();
                let mut clock = Clock::new();
                let values: Vec<f64> = have[r].iter().map(|&i| f64::from(i) * 0.5).collect();
                let got = route(&c, &mut clock, n, &have[r], &values, &want[r])?;
                let cs: Vec<u64> = have[r].iter().map(|&i| counts(i)).collect();
                let prefix = exclusive_prefix(&c, &mut clock, n, &have[r], &cs)?;
                Ok::<_, Error>((got, prefix))
            })
            .unwrap();
            for (r, res) in out.into_iter().enumerate() {
                let (got, prefix) = res.unwrap();
                let expect: Vec<f64> = want[r].iter().map(|&i| f64::from(i) * 0.5).collect();
                assert_eq!(got, expect, "route, {k} ranks, rank {r}");
                let expect: Vec<u64> = have[r].iter().map(|&i| (0..i).map(counts).sum()).collect();
                assert_eq!(prefix, expect, "prefix, {k} ranks, rank {r}");
            }
        }
    }

    #[test]
    fn a_wanted_particle_nobody_has_is_an_error_not_a_hang() {
        let out = run_ranks(2, |c| {
            let mut clock = Clock::new();
            // Rank 1 does not pass particle 3, which rank 0 wants.
            let have: Vec<u32> = if c.rank() == 0 { vec![0, 1] } else { vec![2] };
            let values = vec![1.0; have.len()];
            let want: Vec<u32> = if c.rank() == 0 { vec![3] } else { vec![] };
            route(&c, &mut clock, 4, &have, &values, &want)
        })
        .unwrap();
        assert!(out
            .iter()
            .any(|r| matches!(r, Err(Error::Communication { .. }))));
    }
}
