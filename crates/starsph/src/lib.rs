//! # StarSPH
//!
//! Smoothed particle hydrodynamics for stellar hydrodynamics, in the lineage of
//! Rasio & Shapiro (1992, ApJ 401, 226), StarCrash (Faber 2003) and StarSmasher.
//!
//! Layers (a module uses only those of lower layers, except that in L3 [`gravity`] uses
//! [`collective_tree`] for its distributed tree, and in L5 [`analysis`], [`checkpoint`] and
//! [`simulation`] use [`params`], [`checkpoint`] uses [`remnants`], [`simulation`] uses
//! [`remnants`] and [`checkpoint`], and [`distributed_run`] uses [`simulation`]; see
//! `ARCHITECTURE.md`):
//!
//! | layer | modules |
//! |---|---|
//! | L0 | [`error`], [`math`], [`exact`] (exact solutions of the test problems), [`budget`] (the memory budget of particle sets), [`comm`] (collective operations between ranks: the trait, one rank, ranks as threads), [`exact_sum`] (exactly rounded sums independent of the order of the terms) |
//! | L1 | [`particles`], [`point_mass`] (particles that are only a mass: compact objects, stellar cores), [`kernel`], [`eos`] (equations of state), `mpi_comm` (feature `mpi`: the ranks of an MPI job as a `Communicator`; uses `comm`) |
//! | L2 | [`tree`] (neighbour search), [`pairs`] (the symmetric pair loop every SPH sum runs on), [`io`] (snapshots), [`render`] (images: column density, slices and density-weighted projections on a pixel grid; uses [`kernel`]), [`corotating`] (the centrifugal term and Ω of a relaxation in a rotating frame: a corotating binary, a spinning star) |
//! | L3 | [`smoothing`] (h from N_N), [`density`] (gather-scatter density), [`gravity`] (kernel-softened self-gravity: tree and direct sum, each also distributed), [`decomposition`] (the tree cut into subtrees, contiguous runs of them per rank balanced by cost; sums independent of the rank count; each rank's halo), [`collective_tree`] (the top of the tree computed collectively from particles spread over ranks, and the exchange to the owners of the subtrees), [`interpolate`] (density and the SPH interpolant of any column at arbitrary points: scatter sums through the tree) |
//! | L4 | [`hydro`] (pressure forces, artificial viscosity, du/dt; uses [`density`]'s pair term), [`gradh`] (grad-h smoothing lengths, densities, Ω and ζ; uses [`gravity`]'s softening), [`boundary`] (periodic boundaries by ghost particles; uses [`smoothing`] and [`density`]), [`halo`] (own + halo particles and the one tree of a step; beside [`boundary`]), [`distributed`] (the density of particles spread over ranks, bit-identical to the serial one: decomposition, halos, scatter and gather; uses [`collective_tree`], [`smoothing`], [`density`]), [`setup`] (particle generators and stars), [`disruption`] (the debris of a tidal disruption: remnant, bound and unbound mass, dM/dE, fallback rate; uses [`gravity`]'s softening) |
//! | L5 | [`pipeline`] (the density job: tree, h, density, timed), [`params`] (run parameters, TOML), [`analysis`] (profiles beside exact solutions), [`remnants`] (cores, bound mass, periastra and mergers of a collision), [`checkpoint`] (the state of a run for a bit-exact restart), [`simulation`] (the time loop and its outputs), [`distributed_run`] (the run on particles spread over ranks, byte-identical outputs) |
//!
//! The default build needs nothing but cargo; no C library is linked (the cargo feature `mpi`
//! adds `mpi_comm`, which links the system's MPI library).
#![warn(missing_docs)]

pub mod analysis;
pub mod boundary;
pub mod budget;
pub mod checkpoint;
pub mod collective_tree;
pub mod comm;
pub mod corotating;
pub mod decomposition;
pub mod density;
pub mod disruption;
pub mod distributed;
pub mod distributed_run;
pub mod eos;
pub mod error;
pub mod exact;
pub mod exact_sum;
pub mod gradh;
pub mod gravity;
pub mod halo;
pub mod hydro;
pub mod interpolate;
pub mod io;
pub mod kernel;
pub mod math;
#[cfg(feature = "mpi")]
pub mod mpi_comm;
pub mod pairs;
pub mod params;
pub mod particles;
pub mod pipeline;
pub mod point_mass;
#[cfg(test)]
mod point_mass_tests;
pub mod remnants;
pub mod render;
pub mod setup;
pub mod simulation;
pub mod smoothing;
pub mod tree;

pub use error::{Error, Result};
pub use particles::Particles;
