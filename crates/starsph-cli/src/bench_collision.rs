//! `starsph bench collision`: one full step of a stellar collision (hydro + self-gravity), split by
//! stage. Two unrelaxed n = 1.5 polytropes (M = R = 1, γ = 5/3) of N/2 particles each, 2.2 apart on
//! a parabolic orbit of periastron 0.25 (just before contact), N_N = 48, tree gravity at --theta.

use anyhow::Result;
use clap::Args;
use starsph::params::RunParameters;
use starsph::setup::initial_particles;
use starsph::simulation::{Physics, Simulation};
use std::path::Path;

use crate::{BenchOptions, Reporter};

#[derive(Args)]
pub(crate) struct BenchCollisionArgs {
    /// Total particles (half in each star).
    #[arg(short = 'N', long, default_value_t = 100_000)]
    particles: usize,
    /// Opening angle of the gravity tree.
    #[arg(long, default_value_t = 0.5)]
    theta: f64,
    /// Worker threads (default: all cores).
    #[arg(short = 't', long)]
    threads: Option<usize>,
    /// SPH formulation: grad-h (the default of a run with self-gravity) or gather-scatter.
    #[arg(long, default_value = "grad-h")]
    formulation: starsph::hydro::Formulation,
    #[command(flatten)]
    bench: BenchOptions,
}

pub(crate) fn run(a: BenchCollisionArgs, rep: &Reporter) -> Result<()> {
    crate::check_theta(a.theta)?;
    crate::check_particles_flag("--particles", a.particles)?;
    crate::check_repeat(a.bench.repeat)?;
    let pool = crate::thread_pool(a.threads)?;
    let threads = pool.current_num_threads();
    let per_star = (a.particles / 2).max(1);
    let toml = format!(
        "[run]\nend_time = 1.0\noutput_interval = 1.0\n[sph]\nneighbours = 48\nformulation = \"{}\"\n[eos]\nkind = \"ideal\"\ngamma = 1.6666666666666667\n\
         [gravity]\nsolver = \"tree\"\ntheta = {}\n[initial]\nkind = \"collision\"\nstar = {{ profile = {{ kind = \"polytrope\", n = 1.5 }}, particles = {per_star} }}\n\
         periastron = 0.25\nseparation = 2.2\n",
        a.formulation, a.theta
    );
    let params = RunParameters::from_toml(&toml, Path::new("bench-collision.toml"))?;
    let particles = initial_particles(&params, Path::new("."))?;
    let n = particles.len();
    rep.info(format!("bench collision: {n} particles (two n = 1.5 polytropes), {} formulation, θ = {}, {threads} thread(s), best of {} steps", a.formulation, a.theta, a.bench.repeat));
    let physics = Physics::from_params(&params)?;
    let mut sim = pool.install(|| Simulation::new(physics, particles))?;
    let (best, best_wall) = crate::best_step(&pool, &mut sim, a.bench.repeat)?;
    crate::print_step_split(
        n,
        threads,
        &[
            ("h + density + ∇v", best.density),
            ("  of which tree + h", best.smoothing),
            ("eos", best.eos),
            ("balsara", best.gradients),
            ("forces", best.forces),
            ("gravity", best.gravity),
            ("kick + drift", best.kick_drift),
        ],
        best_wall,
    );
    if a.bench.json {
        outln!(
            "{{\"particles\":{n},\"threads\":{threads},\"formulation\":\"{}\",\"theta\":{},\"step_seconds\":{best_wall},\"density_seconds\":{},\"eos_seconds\":{},\"gradients_seconds\":{},\"forces_seconds\":{},\"gravity_seconds\":{},\"kick_drift_seconds\":{}}}",
            a.formulation, a.theta, best.density, best.eos, best.gradients, best.forces, best.gravity, best.kick_drift
        );
    }
    Ok(())
}
