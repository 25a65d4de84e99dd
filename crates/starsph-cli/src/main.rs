//! `starsph`: the command-line interface of StarSPH. A thin layer: it parses arguments, reads and
//! writes files through the library, shows progress, and reports errors with their context.

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use starsph::io::{self, sph, text, Format, SphHeader, SphSnapshot};
use starsph::kernel::{Kernel, KernelChoice, M4};
use starsph::math::norm;
use starsph::math::Aabb;
use starsph::pipeline::{compute_density, DensityOptions, DensityTimings};
use starsph::setup::clustered::{clumps, plummer};
use starsph::setup::lattice::{lattice, LatticeKind};
use starsph::setup::random::uniform_random;
use starsph::Particles;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

#[macro_use]
mod stdio;

mod bench_collision;
mod convert_cmd;
mod gravity_cmd;
mod info_cmd;
mod interpolate_cmd;
mod launcher;
mod ranks;
mod render_cmd;
mod setup_cmd;

#[derive(Parser)]
#[command(
    name = "starsph",
    version,
    about = "Smoothed particle hydrodynamics for stellar collisions",
    propagate_version = true
)]
pub(crate) struct Cli {
    /// Print nothing but errors (and the requested output).
    #[arg(short, long, global = true, conflicts_with = "verbose")]
    quiet: bool,
    /// Print more detail (repeat for more).
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    verbose: u8,
    /// Memory limit for particle sets: bytes, or a number with K, M, G or T (powers of 1024).
    /// Default: the environment variable STARSPH_MAX_MEMORY, else the memory available now. A
    /// set-up, generator or benchmark that needs more is refused before it allocates.
    #[arg(
        long = "max-memory",
        id = "max_memory",
        global = true,
        value_name = "SIZE",
        value_parser = set_max_memory
    )]
    _max_memory: Option<u64>,
    #[command(subcommand)]
    command: Command,
}

/// Parses `--max-memory` and makes it the process-wide limit ([`starsph::budget`]) as it is
/// parsed, before any command runs.
fn set_max_memory(s: &str) -> Result<u64, String> {
    let bytes = starsph::budget::parse_bytes(s)?;
    starsph::budget::set_process_limit(bytes);
    Ok(bytes)
}

#[derive(Subcommand)]
pub(crate) enum Command {
    /// Compute smoothing lengths and the gather-scatter SPH density of a particle set.
    ///
    /// INPUT and OUTPUT formats follow the extension: `.sph` is a StarSmasher snapshot, anything
    /// else a text table whose first comment line names the columns (x y z m required, h for
    /// --fixed-h); INPUT may also be an `.hdf5`/`.h5` snapshot (with the feature `hdf5`). The text output is `# x y z m h rho nn`, one line per particle in input order.
    Density(DensityArgs),
    /// Kernel-softened self-gravity of a particle set: accelerations and potentials (tree or direct
    /// sum). Smoothing lengths come from the input, or are solved for N_N when it has none. The text
    /// output is `# x y z m h ax ay az phi`, one line per particle in input order.
    Gravity(gravity_cmd::GravityArgs),
    /// Images of snapshots: column density, a slice, or a density-weighted projection, as a PNG
    /// picture, the pixel values (`.txt`, `.npy`), one image per snapshot, or a movie (`.mp4`,
    /// through ffmpeg).
    Render(render_cmd::RenderArgs),
    /// Generate a particle set (uniform random or a lattice) of density 1 in a box.
    Generate(GenerateArgs),
    /// Run a simulation described by a TOML parameter file (see the library's `params` module
    /// and `examples/`): snapshots out0000.sph, out0001.sph, … and energy.csv go to the output
    /// folder, and with self-gravity bound.csv, remnants.csv and events.csv (a disruption run
    /// ends with debris.csv too).
    Run(RunArgs),
    /// Profile of a snapshot along x (binned ρ, v, P, u) beside the exact solution of the run's
    /// problem where one is known (shock tubes), as a text table ready to plot.
    Profile(ProfileArgs),
    /// The density, and the SPH interpolant of other columns, of a snapshot at arbitrary points
    /// (a file of `x y z` or a grid): a text table `# x y z rho …`, one line per point.
    Interpolate(interpolate_cmd::InterpolateArgs),
    /// What a snapshot holds: header, particle count, total mass, energies, extents, ranges of h
    /// and ρ, centre of mass and stars (text, or JSON with --json).
    Info(info_cmd::InfoArgs),
    /// Time the pipeline stages.
    #[command(subcommand)]
    Bench(BenchCommand),
    /// Make initial conditions from a physical model (`setup star`: a polytrope, text or MESA
    /// profile sampled by particles; `setup collision`: two stars on a Keplerian orbit;
    /// `setup binary`: two stars relaxed in corotation).
    #[command(subcommand)]
    Setup(setup_cmd::SetupCommand),
    /// Convert a snapshot between formats by extension: `.sph`, `.hdf5`/`.h5` (GADGET/SWIFT
    /// layout, read by yt; needs the feature `hdf5`) and text tables. `.sph` → `.hdf5` → `.sph`
    /// gives back the same bytes.
    Convert(convert_cmd::ConvertArgs),
}

#[derive(Args)]
struct ProfileArgs {
    /// The run's parameter file (for γ, the box and the exact solution).
    params: PathBuf,
    /// The snapshot (`.sph`, or `.hdf5`/`.h5` with the feature `hdf5`).
    snapshot: PathBuf,
    /// Number of bins: along x across the box (shock tubes), or spherical shells from the origin
    /// out to the outermost particle (Sedov, Noh).
    #[arg(long, default_value_t = 200)]
    bins: usize,
    /// Output table (standard output when absent).
    #[arg(short, long)]
    output: Option<PathBuf>,
}

#[derive(Args)]
pub(crate) struct RunArgs {
    /// The parameter file.
    params: PathBuf,
    /// Output folder (created if missing; default: `<name of the parameter file>-out` here).
    #[arg(short, long)]
    output: Option<PathBuf>,
    /// Worker threads (default: all cores). Results do not depend on it.
    #[arg(short = 't', long)]
    threads: Option<usize>,
    /// Delete the outputs of an earlier run in the output folder (out*.sph snapshots, energy.csv,
    /// bound.csv, remnants.csv, events.csv, debris.csv, checkpoint.bin; nothing else) before
    /// writing; without
    /// it such a folder is refused, unless it holds the checkpoint of a run with the same
    /// parameters, which the run then resumes from.
    #[arg(long, conflicts_with = "resume")]
    overwrite: bool,
    /// Continue the run from the checkpoint in the output folder (checkpoint.bin, written every
    /// `[run] checkpoint_interval` seconds, on SIGTERM or SIGINT and at the end): the outputs
    /// are then byte-identical to those of a run that was not interrupted. A folder holding a
    /// checkpoint of the same parameters is resumed without it too; --resume makes a missing
    /// checkpoint an error. Not with --ranks or under mpirun.
    #[arg(long)]
    resume: bool,
    /// Run the distributed algorithm on this many ranks inside this process (threads standing for
    /// the processes of `mpirun -np K`): the same outputs, byte for byte, as the single-process
    /// run; for checking the distributed code without MPI.
    #[arg(long, value_name = "K")]
    ranks: Option<usize>,
}

#[derive(Args, Clone)]
struct PhysicsArgs {
    /// Target neighbour number N_N (particles, self included, within 2h).
    #[arg(short = 'n', long, default_value_t = 48)]
    neighbours: usize,
    /// Keep the input's smoothing lengths instead of solving for N_N.
    #[arg(long)]
    fixed_h: bool,
    /// Smoothing kernel.
    #[arg(long, default_value = "m4", value_parser = parse_kernel)]
    kernel: KernelChoice,
    /// Worker threads (default: all cores). Results do not depend on it.
    #[arg(short = 't', long)]
    threads: Option<usize>,
}

fn parse_kernel(s: &str) -> Result<KernelChoice, String> {
    s.parse::<KernelChoice>().map_err(|e| e.to_string())
}

#[derive(Args)]
struct DensityArgs {
    /// Input particles (`.sph`, `.hdf5`/`.h5` with the feature `hdf5`, or a text table).
    input: PathBuf,
    /// Output file (`.sph` or a text table); standard output (text) when absent.
    #[arg(short, long)]
    output: Option<PathBuf>,
    #[command(flatten)]
    physics: PhysicsArgs,
    /// Run the distributed algorithm on this many ranks inside this process (threads standing for
    /// the processes of `mpirun -np K`): the same messages and the same output, bit for bit, as the
    /// single-process command; for checking the distributed code without MPI.
    #[arg(long, value_name = "K")]
    ranks: Option<usize>,
}

#[derive(Clone, Copy, ValueEnum)]
enum Distribution {
    /// Uniform random points.
    Uniform,
    /// A lattice (see --lattice).
    Lattice,
    /// A Plummer sphere (scale radius 0.1·box, cut at 100 scale radii, centred in the box, total
    /// mass 1, with the hydrostatic u of a γ = 5/3 gas for G = 1): strongly clustered, h spans
    /// over three decades.
    Plummer,
    /// Clumps, a sheet and coincident pairs over a uniform background (see the library's
    /// `setup::clustered`).
    Clumps,
}

#[derive(Args)]
struct GenerateArgs {
    /// What to generate.
    distribution: Distribution,
    /// Number of particles (a lattice takes the nearest count that tiles the box).
    #[arg(short = 'N', long)]
    particles: usize,
    /// Lattice type.
    #[arg(long, default_value = "fcc", value_parser = parse_lattice)]
    lattice: LatticeKind,
    /// Box: `L` (the cube [0,L]³) or `x0,y0,z0,x1,y1,z1`.
    #[arg(long = "box", default_value = "1", value_parser = parse_box, allow_hyphen_values = true)]
    bounds: Aabb,
    /// Random seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Output file (`.sph` or a text table `# x y z m`, plus `u` where the set has one: plummer).
    #[arg(short, long)]
    output: PathBuf,
}

fn parse_lattice(s: &str) -> Result<LatticeKind, String> {
    s.parse::<LatticeKind>().map_err(|e| e.to_string())
}

fn parse_box(s: &str) -> Result<Aabb, String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|t| {
            t.trim()
                .parse::<f64>()
                .map_err(|_| format!("'{t}' is not a number"))
        })
        .collect::<Result<_, _>>()?;
    let b = match v.as_slice() {
        [l] => Aabb {
            lo: [0.0; 3],
            hi: [*l; 3],
        },
        [x0, y0, z0, x1, y1, z1] => Aabb {
            lo: [*x0, *y0, *z0],
            hi: [*x1, *y1, *z1],
        },
        _ => return Err("give L or x0,y0,z0,x1,y1,z1".into()),
    };
    if (0..3).any(|k| !(b.hi[k] > b.lo[k]) || !b.lo[k].is_finite() || !b.hi[k].is_finite()) {
        return Err("every upper bound must be finite and above its lower bound".into());
    }
    Ok(b)
}

#[derive(Subcommand)]
enum BenchCommand {
    /// Time index build, h solve and density separately (best of --repeat).
    Density(BenchDensityArgs),
    /// Time one full hydro step (h solve, density, EOS, velocity gradients, forces, kick and
    /// drift) on uniform random particles, best of --repeat steps, split by stage.
    Hydro(BenchHydroArgs),
    /// Time one full step of a stellar collision (h, density, hydro forces, tree gravity, kick
    /// and drift) on two polytropes just before contact, best of --repeat steps, split by stage.
    Collision(bench_collision::BenchCollisionArgs),
    /// Time the tree gravity (build + walk) on an n = 1 polytrope and measure its error against
    /// the direct sum on a random sample of particles (best of --repeat).
    Gravity(gravity_cmd::BenchGravityArgs),
}

#[derive(Args)]
struct BenchHydroArgs {
    /// Uniform random particles in the unit box (ideal gas γ = 5/3, u = 1, each velocity component
    /// uniform in [−0.05, 0.05) so that the viscosity is active; open boundaries).
    #[arg(short = 'N', long, default_value_t = 1_000_000)]
    particles: usize,
    /// Target neighbour number N_N.
    #[arg(short = 'n', long, default_value_t = 48)]
    neighbours: usize,
    /// Worker threads (default: all cores).
    #[arg(short = 't', long)]
    threads: Option<usize>,
    /// Equation of state: `ideal` (γ = 5/3) or `gas-radiation` (ideal gas plus radiation,
    /// μ = 0.62 on every particle; u = 1 is then about 10⁷ K).
    #[arg(long, default_value = "ideal", value_parser = ["ideal", "gas-radiation"])]
    eos: String,
    #[command(flatten)]
    bench: BenchOptions,
}

/// Options every benchmark takes.
#[derive(Args)]
struct BenchOptions {
    /// Repetitions (runs, or steps for `bench hydro`); the fastest times are reported.
    #[arg(short, long, default_value_t = 3)]
    repeat: usize,
    /// Print a JSON object as the last line.
    #[arg(long)]
    json: bool,
    /// Random seed of the generated particles.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

#[derive(Args)]
struct BenchDensityArgs {
    /// Particles to time (`.sph` or a text table).
    #[arg(long, conflicts_with = "particles")]
    input: Option<PathBuf>,
    /// Generate this many uniform random particles in the unit box instead (with h for N_N when
    /// --fixed-h).
    #[arg(short = 'N', long, default_value_t = 1_000_000)]
    particles: usize,
    #[command(flatten)]
    physics: PhysicsArgs,
    #[command(flatten)]
    bench: BenchOptions,
}

/// Where status messages go: standard error, a line per message. A message that cannot be
/// written (standard error closed or a broken pipe) is dropped; the work goes on.
struct Reporter {
    quiet: bool,
    verbose: u8,
}

impl Reporter {
    fn info(&self, msg: impl AsRef<str>) {
        if !self.quiet {
            stdio::err_line(msg.as_ref());
        }
    }
    fn detail(&self, msg: impl AsRef<str>) {
        if self.verbose > 0 && !self.quiet {
            stdio::err_line(msg.as_ref());
        }
    }
    /// A spinner with a message per stage (hidden with -q or when stderr is not a terminal).
    fn spinner(&self, msg: &str) -> ProgressBar {
        let pb = if self.quiet {
            ProgressBar::hidden()
        } else {
            ProgressBar::with_draw_target(None, ProgressDrawTarget::stderr())
        };
        pb.set_style(
            ProgressStyle::with_template("{spinner} {msg} [{elapsed}]")
                .unwrap_or_else(|_| ProgressStyle::default_spinner()),
        );
        pb.set_message(msg.to_string());
        pb.enable_steady_tick(Duration::from_millis(120));
        pb
    }
}

fn main() {
    stdio::init();
    let cli = Cli::parse();
    if let Err(e) = stdio::remove_temporaries_on_signals() {
        stdio::err_line(&format!(
            "warning: cannot watch for SIGINT and SIGTERM: {e}"
        ));
    }
    #[cfg(feature = "mpi")]
    if launcher::launcher_size(|name| std::env::var(name).ok()).is_some() {
        std::process::exit(ranks::mpi_main(cli));
    }
    let rep = Reporter {
        quiet: cli.quiet,
        verbose: cli.verbose,
    };
    if let Err(e) = launcher::check_single_process() {
        stdio::err_line(&format!("error: {e:#}"));
        std::process::exit(1);
    }
    if let Err(e) = dispatch(cli.command, &rep) {
        stdio::err_line(&format!("error: {e:#}"));
        std::process::exit(stdio::exit_code(&e));
    }
}

/// Runs one command; a line of output that could not be written fails a command that otherwise
/// succeeded.
fn dispatch(command: Command, rep: &Reporter) -> Result<()> {
    let rep = &rep;
    let result = match command {
        Command::Density(a) => match a.ranks {
            Some(k) => ranks::in_process(k, a.physics.threads, |c| ranks::density_on(c, &a, rep)),
            None => cmd_density(a, rep),
        },
        Command::Generate(a) => cmd_generate(a, rep),
        Command::Run(a) => match a.ranks {
            Some(k) => ranks::in_process(k, a.threads, |c| ranks::run_on(c, &a, rep)),
            None => cmd_run(a, rep),
        },
        Command::Profile(a) => cmd_profile(a, rep),
        Command::Bench(BenchCommand::Density(a)) => cmd_bench_density(a, rep),
        Command::Bench(BenchCommand::Hydro(a)) => cmd_bench_hydro(a, rep),
        Command::Bench(BenchCommand::Collision(a)) => bench_collision::run(a, rep),
        Command::Setup(c) => setup_cmd::run(c, rep),
        Command::Gravity(a) => match a.ranks {
            Some(k) => ranks::in_process(k, a.threads, |c| gravity_cmd::gravity_on(c, &a, rep)),
            None => gravity_cmd::cmd_gravity(a, rep),
        },
        Command::Bench(BenchCommand::Gravity(a)) => gravity_cmd::cmd_bench_gravity(a, rep),
        Command::Render(a) => render_cmd::cmd_render(a, rep),
        Command::Interpolate(a) => interpolate_cmd::run(a, rep),
        Command::Info(a) => info_cmd::run(a),
        Command::Convert(a) => convert_cmd::run(a, rep),
    };
    result.and_then(|()| match stdio::take_stdout_failure() {
        Some(e) => Err(e.into()),
        None => Ok(()),
    })
}

pub(crate) fn thread_pool(threads: Option<usize>) -> Result<rayon::ThreadPool> {
    let mut b = rayon::ThreadPoolBuilder::new();
    if let Some(t) = threads {
        if t == 0 {
            bail!("--threads must be at least 1");
        }
        b = b.num_threads(t);
    }
    b.build().context("cannot start the worker threads")
}

fn options(p: &PhysicsArgs) -> DensityOptions {
    DensityOptions {
        neighbours: p.neighbours,
        fixed_h: p.fixed_h,
        kernel: p.kernel,
        ..Default::default()
    }
}

fn read_particles(path: &Path, fixed_h: bool) -> Result<io::Input> {
    let input = io::read_input(path)
        .with_context(|| format!("cannot read particles from {}", path.display()))?;
    if input.particles.is_empty() {
        bail!("{}: no particles", path.display());
    }
    if fixed_h && !input.has_h {
        bail!(
            "{}: --fixed-h needs smoothing lengths, but the table has no 'h' column",
            path.display()
        );
    }
    Ok(input)
}

fn cmd_density(a: DensityArgs, rep: &Reporter) -> Result<()> {
    // `-o` may name the input itself: it is read whole before the output replaces it
    // atomically, and rewriting a table with its smoothing lengths and densities is a use.
    if a.output.is_none() {
        stdio::check_stdout()?;
    }
    let pool = thread_pool(a.physics.threads)?;
    let opts = options(&a.physics);
    let t0 = Instant::now();
    let pb = rep.spinner(&format!("reading {}", a.input.display()));
    let mut input = read_particles(&a.input, opts.fixed_h)?;
    let n = input.particles.len();
    pb.set_message(format!(
        "density of {n} particles (N_N = {}, kernel {})",
        opts.neighbours, opts.kernel
    ));
    let timings = pool
        .install(|| compute_density(&mut input.particles, &opts))
        .map_err(|e| located(e, &input, &a.input, "density"))?;
    pb.set_message("writing");
    match &a.output {
        Some(out) => write_output(out, &input, &opts)
            .with_context(|| format!("cannot write {}", out.display()))?,
        None => stdio::write_stdout(|w| text::write_density_table_to(w, &input.particles))?,
    }
    pb.finish_and_clear();
    summary(
        rep,
        &input.particles,
        &opts,
        &timings,
        pool.current_num_threads(),
        t0.elapsed().as_secs_f64(),
        a.output.as_deref(),
    );
    Ok(())
}

/// An error of the `what` job (`density`, `gravity`) on the particles of `path`: about one particle,
/// with its line or record in the file; otherwise with the job and the file as context.
pub(crate) fn located(
    e: starsph::Error,
    input: &io::Input,
    path: &Path,
    what: &str,
) -> anyhow::Error {
    match input.in_file(path, e) {
        e @ starsph::Error::InFile { .. } => anyhow::Error::new(e),
        e => anyhow::Error::new(e).context(format!("{what} of {}", path.display())),
    }
}

/// Before any work: the output file `output` is none of `inputs`; without one, standard output
/// (where the output goes) is open.
pub(crate) fn check_destination(output: Option<&Path>, inputs: &[&Path]) -> Result<()> {
    match output {
        Some(out) => io::check_not_input(out, inputs)?,
        None => stdio::check_stdout()?,
    }
    Ok(())
}

/// The check of every `--theta`, made before any work: the bounds of `[gravity] theta`
/// ([`starsph::gravity::check_opening_angle`]).
pub(crate) fn check_theta(theta: f64) -> Result<()> {
    Ok(starsph::gravity::check_opening_angle("--theta", theta)?)
}

fn write_output(out: &Path, input: &io::Input, opts: &DensityOptions) -> Result<()> {
    match Format::from_path(out) {
        Format::Sph => {
            let (mut header, cooling) = input.sph.clone().unwrap_or((SphHeader::default(), None));
            header.nnopt =
                i32::try_from(opts.neighbours).context("N_N does not fit the header's i32")?;
            let snap = SphSnapshot {
                header,
                particles: input.particles.clone(),
                cooling,
            };
            sph::write(out, &snap)?;
        }
        Format::Text => text::write_density_table(out, &input.particles)?,
    }
    Ok(())
}

fn summary(
    rep: &Reporter,
    p: &Particles,
    opts: &DensityOptions,
    t: &DensityTimings,
    threads: usize,
    wall: f64,
    out: Option<&Path>,
) {
    let n = p.len();
    let (hmin, hmax) = p
        .smoothing_length
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(a, b), &h| (a.min(h), b.max(h)));
    let (rmin, rmax) = p
        .density
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(a, b), &r| (a.min(r), b.max(r)));
    let (cmin, cmax) = p
        .neighbour_count
        .iter()
        .fold((u32::MAX, 0u32), |(a, b), &c| (a.min(c), b.max(c)));
    let mean_count = p.neighbour_count.iter().map(|&c| c as f64).sum::<f64>() / n as f64;
    rep.info(format!(
        "{n} particles, N_N = {}, kernel {}, {} h, {threads} thread(s): density {rmin:.6e} .. {rmax:.6e}, h {hmin:.6e} .. {hmax:.6e}, neighbours {cmin} .. {cmax} (mean {mean_count:.2})",
        opts.neighbours,
        opts.kernel,
        if opts.fixed_h { "fixed" } else { "exact-N_N" },
    ));
    rep.detail(format!(
        "index {:.3} s, h {:.3} s, density {:.3} s, wall {wall:.3} s (with I/O)",
        t.index_seconds, t.h_seconds, t.density_seconds
    ));
    if let Some(o) = out {
        rep.info(format!("wrote {}", o.display()));
    }
}

fn cmd_generate(a: GenerateArgs, rep: &Reporter) -> Result<()> {
    check_particles_flag("--particles", a.particles)?;
    let p = match a.distribution {
        Distribution::Uniform => uniform_random(a.particles, a.bounds, volume(&a.bounds), a.seed)?,
        Distribution::Lattice => lattice(a.lattice, a.particles, a.bounds)?,
        Distribution::Plummer => plummer_in_box(a.particles, &a.bounds, a.seed)?,
        Distribution::Clumps => clumps(a.particles, a.bounds, a.seed)?,
    };
    match Format::from_path(&a.output) {
        Format::Sph => sph::write(
            &a.output,
            &SphSnapshot {
                header: SphHeader::default(),
                particles: p.clone(),
                cooling: None,
            },
        )?,
        Format::Text => {
            use text::Column::{M, U, X, Y, Z};
            let with_u = p.internal_energy.iter().any(|&u| u != 0.0);
            text::write_columns(
                &a.output,
                &p,
                if with_u {
                    &[X, Y, Z, M, U]
                } else {
                    &[X, Y, Z, M]
                },
            )?
        }
    }
    rep.info(format!(
        "wrote {} particles to {}",
        p.len(),
        a.output.display()
    ));
    Ok(())
}

/// Checks `n` particles asked for by the command-line flag `flag` against the process-wide memory
/// budget ([`starsph::budget::MemoryBudget::process`]), before anything is allocated.
pub(crate) fn check_particles_flag(flag: &str, n: usize) -> Result<()> {
    starsph::budget::MemoryBudget::process()?.check_particles(flag, &n, n as f64)?;
    Ok(())
}

/// The most repetitions a benchmark takes (`--repeat`).
const MAX_REPEAT: usize = 10_000;

/// Checks that `--repeat` is at most [`MAX_REPEAT`], so that no benchmark runs for ever.
pub(crate) fn check_repeat(repeat: usize) -> Result<()> {
    if repeat > MAX_REPEAT {
        bail!("--repeat = {repeat} is more than the {MAX_REPEAT} repetitions a benchmark may take");
    }
    Ok(())
}

/// A Plummer sphere of total mass 1, scale radius 0.1 of the box's shortest edge, truncated at 100
/// scale radii, centred in the box.
fn plummer_in_box(n: usize, b: &Aabb, seed: u64) -> Result<Particles> {
    let e = b.extent();
    let a = 0.1 * e[0].min(e[1]).min(e[2]);
    let mut p = plummer(n, a, 100.0, 1.0, seed)?;
    for q in p.position.iter_mut() {
        for k in 0..3 {
            q[k] += 0.5 * (b.lo[k] + b.hi[k]);
        }
    }
    Ok(p)
}

/// What `starsph run` needs before it starts: the parameters, the folder of the parameter file,
/// the output folder and the run's options.
pub(crate) struct RunSetup {
    pub(crate) params: starsph::params::RunParameters,
    pub(crate) base: PathBuf,
    pub(crate) out: PathBuf,
    pub(crate) options: starsph::simulation::RunOptions,
}

/// Reads the parameters of `starsph run` and says what the run will do.
pub(crate) fn run_setup(a: &RunArgs, rep: &Reporter) -> Result<RunSetup> {
    let params = starsph::params::RunParameters::read(&a.params)?;
    let base = a
        .params
        .parent()
        .map_or_else(|| PathBuf::from("."), Path::to_path_buf);
    let out = a.output.clone().unwrap_or_else(|| {
        let stem = a
            .params
            .file_stem()
            .map_or_else(|| "run".into(), |s| s.to_string_lossy().into_owned());
        PathBuf::from(format!("{stem}-out"))
    });
    let options = starsph::simulation::RunOptions {
        existing: if a.overwrite {
            starsph::simulation::ExistingOutputs::Overwrite
        } else {
            starsph::simulation::ExistingOutputs::Refuse
        },
        resume: if a.resume {
            starsph::simulation::Resume::Required
        } else {
            starsph::simulation::Resume::Auto
        },
        inputs: vec![a.params.clone()],
    };
    rep.info(format!(
        "formulation {}, energy equation {}",
        params.sph.formulation_for(params.gravity.is_some()),
        params.sph.energy_equation
    ));
    if let starsph::params::InitialSection::Binary(b) = &params.initial {
        rep.info(format!(
            "binary: each star relaxed for {} dynamical times, then both for {} orbits in the corotating frame, before the run starts",
            b.relax_time, b.corotating_time
        ));
    }
    if let starsph::params::InitialSection::Collision(c) = &params.initial {
        let relax_time = c.relax_time;
        if relax_time > 0.0 {
            let stars = if c.star2.is_some() {
                "each star"
            } else {
                "the star (both are copies of it)"
            };
            rep.info(format!(
                "relaxing {stars} for {relax_time} dynamical times before the collision starts"
            ));
        }
    }
    Ok(RunSetup {
        params,
        base,
        out,
        options,
    })
}

/// The progress bar of a run to `end` (hidden with `-q`) and its update after a step.
pub(crate) fn run_progress(rep: &Reporter) -> ProgressBar {
    const TICKS: u64 = 10_000;
    let pb = if rep.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::with_draw_target(Some(TICKS), ProgressDrawTarget::stderr())
    };
    pb.set_style(
        ProgressStyle::with_template("{bar:30} t = {msg} [{elapsed} < {eta}]")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    pb
}

/// Moves the bar of [`run_progress`] to time `time` after step `step`.
pub(crate) fn show_progress(pb: &ProgressBar, end: f64, time: f64, step: u64) {
    const TICKS: u64 = 10_000;
    pb.set_position(if end > 0.0 {
        ((time / end) * TICKS as f64) as u64
    } else {
        TICKS
    });
    pb.set_message(format!("{time:.5} / {end} (step {step})"));
}

/// The summary of a finished run.
pub(crate) fn report_run(
    rep: &Reporter,
    summary: &starsph::simulation::RunSummary,
    out: &Path,
    wall: f64,
) {
    rep.info(format!(
        "{} steps, t = {:.6}, {} snapshots in {}, wall {:.2} s; energy drift {:.3e} (E = {:.9e} → {:.9e}), momentum ({:.2e}, {:.2e}, {:.2e}){}",
        summary.steps,
        summary.last.time,
        summary.snapshots,
        out.display(),
        wall,
        summary.energy_drift(),
        summary.first.total(),
        summary.last.total(),
        summary.last.momentum[0],
        summary.last.momentum[1],
        summary.last.momentum[2],
        if summary.floored > 0 { format!(", u floored to 0 {} times (creating energy {:.3e})", summary.floored, summary.floor_energy) } else { String::new() }
    ));
    // The cores of each pair of stars (events.csv).
    for e in &summary.events {
        let passages: Vec<String> = e
            .periastra
            .iter()
            .map(|p| format!("{:.3} (separation {:.3})", p.time, p.separation))
            .collect();
        rep.info(format!(
            "stars {} and {}: periastron passages at t = {}; {}",
            e.stars.0,
            e.stars.1,
            if passages.is_empty() {
                "none".to_string()
            } else {
                passages.join(", ")
            },
            match e.merger {
                Some((t, _)) => format!("cores merged from t = {t:.3}"),
                None => "cores not merged".to_string(),
            }
        ));
    }
}

fn cmd_run(a: RunArgs, rep: &Reporter) -> Result<()> {
    let pool = thread_pool(a.threads)?;
    let setup = run_setup(&a, rep)?;
    let end = setup.params.run.end_time;
    let pb = run_progress(rep);
    let t0 = Instant::now();
    // With checkpoints, SIGINT and SIGTERM stop the run between two steps, after a checkpoint,
    // from the end of its first step on (before, during the set-up, they stop it at once).
    let checkpoints = setup.params.run.checkpoint_interval > 0.0;
    let result = pool.install(|| {
        starsph::simulation::run_controlled(
            &setup.params,
            &setup.base,
            &setup.out,
            &setup.options,
            || stdio::stop_requested().is_some(),
            |time, step| {
                stdio::defer_signals(checkpoints);
                show_progress(&pb, end, time, step)
            },
        )
    });
    stdio::defer_signals(false);
    let summary = result.with_context(|| format!("run of {}", a.params.display()))?;
    pb.finish_and_clear();
    report_resume_and_stop(rep, &summary, &setup.out, &a.params);
    report_run(rep, &summary, &setup.out, t0.elapsed().as_secs_f64());
    Ok(())
}

/// Says that the run resumed from its checkpoint, and for a run stopped by a signal, where its
/// checkpoint is and how to continue (then exits with 128 + the signal's number).
pub(crate) fn report_resume_and_stop(
    rep: &Reporter,
    summary: &starsph::simulation::RunSummary,
    out: &std::path::Path,
    params: &std::path::Path,
) {
    if let Some((step, time)) = summary.resumed_from {
        rep.info(format!(
            "resumed from {} (step {step}, t = {time})",
            out.join(starsph::checkpoint::CHECKPOINT_NAME).display()
        ));
    }
    if summary.stopped {
        if let Some(signal) = stdio::stop_requested() {
            stdio::stop_on_signal(
                signal,
                &format!(
                    "at step {}, t = {}; checkpoint {} written (continue with `starsph run {} -o {} --resume`)",
                    summary.steps,
                    summary.last.time,
                    out.join(starsph::checkpoint::CHECKPOINT_NAME).display(),
                    params.display(),
                    out.display()
                ),
            );
        }
    }
}

fn cmd_profile(a: ProfileArgs, rep: &Reporter) -> Result<()> {
    use starsph::analysis::{exact_solution, is_radial, profile_r, profile_table, profile_x};
    if a.bins == 0 {
        bail!("--bins must be at least 1");
    }
    if a.bins > MAX_BINS {
        bail!(
            "--bins = {} is more than the {MAX_BINS} bins a profile may have",
            a.bins
        );
    }
    check_destination(a.output.as_deref(), &[&a.params, &a.snapshot])?;
    let params = starsph::params::RunParameters::read(&a.params)?;
    let snap = io::read_snapshot(&a.snapshot)?;
    let gamma = match params.eos {
        starsph::params::EosSection::Ideal { gamma }
        | starsph::params::EosSection::Polytropic { gamma, .. } => gamma,
        starsph::params::EosSection::Isothermal { .. } => 2.0,
        starsph::params::EosSection::GasRadiation { .. } => bail!(
            "{}: `profile` computes P = (γ − 1) ρ u, which [eos] kind = \"gas-radiation\" does not have",
            a.params.display()
        ),
    };
    let p = &snap.particles;
    let exact = exact_solution(&params);
    let table = if is_radial(&params) {
        let r_max = p.position.iter().map(norm).fold(0.0, f64::max) * (1.0 + 1e-12) + 1e-300;
        profile_table(
            &profile_r(p, gamma, r_max, a.bins),
            "r",
            exact.as_ref(),
            snap.header.t,
            gamma,
        )
    } else {
        let (lo, hi) = match (params.boundary.lo, params.boundary.hi) {
            (Some(lo), Some(hi)) => (lo[0], hi[0]),
            _ => p
                .position
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), q| {
                    (a.min(q[0]), b.max(q[0] * (1.0 + 1e-12) + 1e-300))
                }),
        };
        profile_table(
            &profile_x(p, gamma, lo, hi, a.bins),
            "x",
            exact.as_ref(),
            snap.header.t,
            gamma,
        )
    };
    match &a.output {
        Some(out) => {
            io::atomic_write(out, |w| w.write_all(table.as_bytes()))?;
            rep.info(format!("wrote {} (t = {})", out.display(), snap.header.t));
        }
        None => stdio::write_stdout(|w| w.write_all(table.as_bytes()))?,
    }
    Ok(())
}

/// The most bins `starsph profile` takes (each is a row of the table, up to about 200 bytes).
const MAX_BINS: usize = 1_000_000;

fn volume(b: &Aabb) -> f64 {
    let e = b.extent();
    e[0] * e[1] * e[2]
}

/// Advances `sim` by `repeat` (at least 1) steps of its allowed dt on `pool`; the stage timings and
/// the wall time of the fastest step.
pub(crate) fn best_step(
    pool: &rayon::ThreadPool,
    sim: &mut starsph::simulation::Simulation,
    repeat: usize,
) -> Result<(starsph::simulation::StepTimings, f64)> {
    let mut best = starsph::simulation::StepTimings::default();
    let mut best_wall = f64::INFINITY;
    for _ in 0..repeat.max(1) {
        let dt = sim.allowed_dt();
        let t0 = Instant::now();
        pool.install(|| sim.advance(dt))?;
        let wall = t0.elapsed().as_secs_f64();
        if wall < best_wall {
            best_wall = wall;
            best = sim.timings;
        }
    }
    Ok((best, best_wall))
}

/// Prints a step's wall time per stage and in total, in seconds and µs per particle per core.
pub(crate) fn print_step_split(
    particles: usize,
    threads: usize,
    stages: &[(&str, f64)],
    step_seconds: f64,
) {
    let us_core = |s: f64| s * 1e6 * threads as f64 / particles as f64;
    outln!("particles            {particles}");
    outln!("threads              {threads}");
    for (name, s) in stages {
        outln!("{name:<20} {s:.4} s  ({:.3} µs/particle/core)", us_core(*s));
    }
    outln!(
        "step                 {step_seconds:.4} s  ({:.3} µs/particle/core)",
        us_core(step_seconds)
    );
}

/// Peak resident memory of this process in bytes (Linux `VmHWM`), if known.
fn peak_rss_bytes() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

fn cmd_bench_hydro(a: BenchHydroArgs, rep: &Reporter) -> Result<()> {
    use starsph::simulation::{Physics, Simulation};
    if a.bench.repeat == 0 {
        bail!("--repeat must be at least 1");
    }
    check_particles_flag("--particles", a.particles)?;
    check_repeat(a.bench.repeat)?;
    let pool = thread_pool(a.threads)?;
    let threads = pool.current_num_threads();
    let unit = Aabb {
        lo: [0.0; 3],
        hi: [1.0; 3],
    };
    let mut p = uniform_random(a.particles, unit, 1.0, a.bench.seed)?;
    let mut rng = starsph::setup::random::Xoshiro256PlusPlus::seed_from_u64(a.bench.seed ^ 0x5eed);
    for v in p.velocity.iter_mut() {
        *v = [
            0.1 * (rng.uniform_f64() - 0.5),
            0.1 * (rng.uniform_f64() - 0.5),
            0.1 * (rng.uniform_f64() - 0.5),
        ];
    }
    p.internal_energy.fill(1.0);
    p.mean_molecular_weight.fill(0.62);
    let eos: Box<dyn starsph::eos::EquationOfState> = if a.eos == "gas-radiation" {
        Box::new(starsph::eos::GasRadiation::per_particle())
    } else {
        Box::new(starsph::eos::IdealGas::new(5.0 / 3.0)?)
    };
    let physics = Physics::new(KernelChoice::M4, eos, a.neighbours);
    rep.info(format!(
        "bench hydro: {} uniform random particles, N_N = {}, {} equation of state, {threads} thread(s), best of {} steps",
        a.particles, a.neighbours, a.eos, a.bench.repeat
    ));
    let mut sim = pool.install(|| Simulation::new(physics, p))?;
    let (best, best_wall) = best_step(&pool, &mut sim, a.bench.repeat)?;
    let n = a.particles as f64;
    let us_core = |s: f64| s * 1e6 * threads as f64 / n;
    print_step_split(
        a.particles,
        threads,
        &[
            ("h + density + ∇v", best.density),
            ("  of which tree + h", best.smoothing),
            ("eos", best.eos),
            ("balsara", best.gradients),
            ("forces", best.forces),
            ("kick + drift", best.kick_drift),
        ],
        best_wall,
    );
    if a.bench.json {
        outln!(
            "{{\"particles\":{},\"threads\":{threads},\"neighbours\":{},\"step_seconds\":{best_wall},\"density_seconds\":{},\"eos_seconds\":{},\"gradients_seconds\":{},\"forces_seconds\":{},\"kick_drift_seconds\":{},\"us_per_particle_per_core\":{}}}",
            a.particles, a.neighbours, best.density, best.eos, best.gradients, best.forces, best.kick_drift, us_core(best_wall)
        );
    }
    Ok(())
}

fn cmd_bench_density(a: BenchDensityArgs, rep: &Reporter) -> Result<()> {
    if a.bench.repeat == 0 {
        bail!("--repeat must be at least 1");
    }
    check_repeat(a.bench.repeat)?;
    let pool = thread_pool(a.physics.threads)?;
    let opts = options(&a.physics);
    let mut p = match &a.input {
        Some(path) => {
            let input = read_particles(path, opts.fixed_h)?;
            input
                .particles
                .validate(opts.fixed_h)
                .map_err(|e| located(e, &input, path, "density"))?;
            input.particles
        }
        None => {
            check_particles_flag("--particles", a.particles)?;
            let unit = Aabb {
                lo: [0.0; 3],
                hi: [1.0; 3],
            };
            let mut p = uniform_random(a.particles, unit, 1.0, a.bench.seed)?;
            // h for N_N: N_N = (32π/3) n h³ (support 2h), n = N in the unit box.
            let h = 0.5
                * (3.0 * opts.neighbours as f64
                    / (4.0 * std::f64::consts::PI * a.particles as f64))
                    .cbrt();
            p.smoothing_length.fill(h);
            p
        }
    };
    let n = p.len();
    let threads = pool.current_num_threads();
    let source = a.input.as_ref().map_or_else(
        || format!("{n} uniform random particles"),
        |p| p.display().to_string(),
    );
    rep.info(format!(
        "bench density: {source}, N_N = {}, kernel {}, {} h, {threads} thread(s), best of {}",
        opts.neighbours,
        opts.kernel,
        if opts.fixed_h { "fixed" } else { "exact-N_N" },
        a.bench.repeat
    ));
    let pb = if rep.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::with_draw_target(Some(a.bench.repeat as u64), ProgressDrawTarget::stderr())
    };
    pb.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} runs [{elapsed}]")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let mut best = DensityTimings {
        index_seconds: f64::INFINITY,
        h_seconds: f64::INFINITY,
        density_seconds: f64::INFINITY,
    };
    let mut mean_count = 0.0;
    for _ in 0..a.bench.repeat {
        // Every stage overwrites its outputs, so the same store is reused.
        let t = pool.install(|| compute_density(&mut p, &opts))?;
        best.index_seconds = best.index_seconds.min(t.index_seconds);
        best.h_seconds = best.h_seconds.min(t.h_seconds);
        best.density_seconds = best.density_seconds.min(t.density_seconds);
        mean_count = p.neighbour_count.iter().map(|&c| c as f64).sum::<f64>() / n as f64;
        pb.inc(1);
    }
    pb.finish_and_clear();
    let total = best.total_seconds();
    let us_core = |s: f64| s * 1e6 * threads as f64 / n as f64;
    let pairs = mean_count * n as f64;
    // Candidates the density pass visits per neighbour found (not timed): every kernel here has
    // support 2h.
    let mut tree = starsph::tree::Tree::build(&p.position)?;
    let visited = pool.install(|| {
        starsph::pairs::candidates_visited(&mut tree, &p.smoothing_length, M4.support())
    })?;
    let per_neighbour = visited as f64 / pairs;
    let rss = peak_rss_bytes();
    outln!("particles            {n}");
    outln!("threads              {threads}");
    outln!(
        "neighbours (N_N)     {} (mean gather count {mean_count:.2})",
        opts.neighbours
    );
    outln!(
        "index build          {:.4} s  ({:.3} µs/particle/core)",
        best.index_seconds,
        us_core(best.index_seconds)
    );
    outln!(
        "h solve              {:.4} s  ({:.3} µs/particle/core)",
        best.h_seconds,
        us_core(best.h_seconds)
    );
    outln!(
        "density              {:.4} s  ({:.3} µs/particle/core, {:.3e} gather interactions/s)",
        best.density_seconds,
        us_core(best.density_seconds),
        pairs / best.density_seconds
    );
    outln!("candidates visited   {per_neighbour:.2} per neighbour found");
    outln!(
        "total                {:.4} s  ({:.3} µs/particle/core)",
        total,
        us_core(total)
    );
    if let Some(r) = rss {
        outln!(
            "peak memory          {:.1} MiB ({:.0} bytes/particle, whole process)",
            r as f64 / 1048576.0,
            r as f64 / n as f64
        );
    }
    if a.bench.json {
        let mut w = std::io::stdout().lock();
        writeln!(
            w,
            "{{\"particles\":{n},\"threads\":{threads},\"neighbours\":{},\"kernel\":\"{}\",\"fixed_h\":{},\"repeat\":{},\"index_seconds\":{},\"h_seconds\":{},\"density_seconds\":{},\"total_seconds\":{},\"us_per_particle_per_core\":{},\"mean_neighbour_count\":{mean_count},\"candidates_per_neighbour\":{per_neighbour},\"peak_rss_bytes\":{}}}",
            opts.neighbours,
            opts.kernel,
            opts.fixed_h,
            a.bench.repeat,
            best.index_seconds,
            best.h_seconds,
            best.density_seconds,
            total,
            us_core(total),
            rss.map_or("null".to_string(), |r| r.to_string())
        )?;
    }
    Ok(())
}
