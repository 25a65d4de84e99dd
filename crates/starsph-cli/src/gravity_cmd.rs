//! `starsph gravity` (accelerations and potentials of a particle file) and `starsph bench gravity`
//! (tree build + walk on an n = 1 polytrope, error against the direct sum on a sample).

use super::{
    check_theta, located, parse_kernel, peak_rss_bytes, read_particles, thread_pool, BenchOptions,
    Reporter,
};
use anyhow::{bail, Context, Result};
use clap::Args;
use starsph::comm::Communicator;
use starsph::gravity::{
    compute_gravity, potential_energy, rms_relative_error, BarnesHut, DirectSum, GravityOptions,
    GravitySolver, GravityWorkspace, SolverKind, TreeGravityStats,
};
use starsph::io::{self, sph, text, Format, SphHeader, SphSnapshot};
use starsph::kernel::{KernelChoice, M4};
use starsph::pipeline::{compute_density, DensityOptions};
use starsph::setup::random::Xoshiro256PlusPlus;
use starsph::setup::spherical::polytrope_n1;
use starsph::smoothing::exact_smoothing_lengths;
use starsph::tree::Tree;
use std::io::Write;
use std::path::Path;
use std::time::Instant;

fn parse_solver(s: &str) -> Result<SolverKind, String> {
    s.parse::<SolverKind>().map_err(|e| e.to_string())
}

/// Arguments of `starsph gravity`.
#[derive(Args)]
pub(crate) struct GravityArgs {
    /// Input particles (`.sph`, `.hdf5`/`.h5` with the feature `hdf5`, or a text table with x y
    /// z m, and h if known).
    input: std::path::PathBuf,
    /// Output file: `.sph` (the input's fields with vxdot… and grpot set) or a text table
    /// `# x y z m h ax ay az phi`; standard output (text) when absent.
    #[arg(short, long)]
    output: Option<std::path::PathBuf>,
    /// Solver: `tree` (Barnes–Hut, quadrupole) or `direct` (O(N²) sum).
    #[arg(long, default_value = "tree", value_parser = parse_solver)]
    solver: SolverKind,
    /// Opening angle θ of the tree.
    #[arg(long, default_value_t = starsph::gravity::DEFAULT_OPENING_ANGLE)]
    theta: f64,
    /// Neighbour number N_N for the smoothing lengths when the input has none (h softens gravity).
    #[arg(long = "nn", short = 'n', default_value_t = 48)]
    neighbours: usize,
    /// Kernel whose mass distribution softens gravity (and that solves h when the input has none).
    #[arg(long, default_value = "m4", value_parser = parse_kernel)]
    kernel: KernelChoice,
    /// Gravitational constant G (code units: 1).
    #[arg(short = 'G', long = "gravitational-constant", default_value_t = 1.0)]
    gravitational_constant: f64,
    /// Worker threads (default: all cores). Results do not depend on it.
    #[arg(short = 't', long)]
    pub(crate) threads: Option<usize>,
    /// Run distributed on this many ranks inside this process (threads standing for the processes
    /// of `mpirun -np K`): the same output, bit for bit.
    #[arg(long, value_name = "K")]
    pub(crate) ranks: Option<usize>,
}

/// Arguments of `starsph bench gravity`.
#[derive(Args)]
pub(crate) struct BenchGravityArgs {
    /// Particles of an n = 1 polytrope (M = R = 1, sampled by inverting M(<r), seeded), h for N_N.
    #[arg(short = 'N', long, default_value_t = 1_000_000)]
    particles: usize,
    /// Opening angle θ.
    #[arg(long, default_value_t = starsph::gravity::DEFAULT_OPENING_ANGLE)]
    theta: f64,
    /// Neighbour number N_N of the smoothing lengths (solved once, not timed).
    #[arg(long = "nn", short = 'n', default_value_t = 48)]
    neighbours: usize,
    /// Random particles whose direct-sum forces measure the tree's error (0: none).
    #[arg(long, default_value_t = 1000)]
    targets: usize,
    /// Also time the full O(N²) direct sum and measure the error on every particle.
    #[arg(long)]
    direct: bool,
    /// Maximum particles per leaf of the gravity tree.
    #[arg(long, default_value_t = starsph::gravity::DEFAULT_GRAVITY_LEAF_SIZE)]
    leaf_size: usize,
    /// Maximum targets per group of the tree walk.
    #[arg(long, default_value_t = starsph::gravity::DEFAULT_GROUP_SIZE)]
    group_size: usize,
    /// Leave the walk's net force and torque in (no momentum correction; for comparison).
    #[arg(long)]
    no_momentum_correction: bool,
    /// Worker threads (default: all cores).
    #[arg(short = 't', long)]
    threads: Option<usize>,
    #[command(flatten)]
    bench: BenchOptions,
}

pub(crate) fn cmd_gravity(a: GravityArgs, rep: &Reporter) -> Result<()> {
    let pool = thread_pool(a.threads)?;
    let t0 = Instant::now();
    let (mut input, has_h) = read_gravity_input(&a)?;
    let mut h_note = "h from the input";
    if !has_h {
        let opts = DensityOptions {
            neighbours: a.neighbours,
            fixed_h: false,
            kernel: a.kernel,
            ..Default::default()
        };
        pool.install(|| compute_density(&mut input.particles, &opts))
            .map_err(|e| located(e, &input, &a.input, "gravity"))?;
        h_note = solved_h_note(&input);
    }
    let options = GravityOptions {
        solver: a.solver,
        opening_angle: a.theta,
        gravitational_constant: a.gravitational_constant,
        kernel: a.kernel,
    };
    let p = &mut input.particles;
    let stats = pool
        .install(|| {
            compute_gravity(
                &options,
                &p.position,
                &p.mass,
                &p.smoothing_length,
                &mut p.acceleration,
                &mut p.potential,
            )
        })
        .map_err(|e| located(e, &input, &a.input, "gravity"))?;
    let threads = pool.current_num_threads().to_string();
    finish_gravity(&a, &input, h_note, &stats, &threads, t0, rep)
}

/// The input of `starsph gravity`, checked before any work, and whether it has smoothing lengths
/// to use (a snapshot whose h are all 0, written before any density pass, has none to give: they
/// are solved for N_N as for a table without an `h` column).
fn read_gravity_input(a: &GravityArgs) -> Result<(io::Input, bool)> {
    check_theta(a.theta)?;
    crate::check_destination(a.output.as_deref(), &[&a.input])?;
    let input = read_particles(&a.input, false)?;
    let h_all_zero = input.particles.smoothing_length.iter().all(|&h| h == 0.0);
    let has_h = input.has_h && !h_all_zero;
    input
        .particles
        .validate(has_h)
        .map_err(|e| located(e, &input, &a.input, "gravity"))?;
    Ok((input, has_h))
}

/// How the smoothing lengths were found when the input had none to give.
fn solved_h_note(input: &io::Input) -> &'static str {
    if input.has_h {
        "h for N_N (the input's h are all 0)"
    } else {
        "h for N_N"
    }
}

/// Writes the result of `starsph gravity` and its summary.
fn finish_gravity(
    a: &GravityArgs,
    input: &io::Input,
    h_note: &str,
    stats: &TreeGravityStats,
    threads: &str,
    t0: Instant,
    rep: &Reporter,
) -> Result<()> {
    let p = &input.particles;
    let n = p.len();
    match &a.output {
        Some(out) => write_gravity(out, input, a.neighbours)
            .with_context(|| format!("cannot write {}", out.display()))?,
        None => crate::stdio::write_stdout(|w| write_gravity_table_to(w, p))?,
    }
    let e_pot = potential_energy(&p.mass, &p.potential)?;
    let theta = if a.solver == SolverKind::Tree {
        format!(", θ = {}", a.theta)
    } else {
        String::new()
    };
    rep.info(format!(
        "{n} particles, solver {}{theta}, kernel {}, {h_note}, G = {}, {threads} thread(s): E_pot = {e_pot:.9e}",
        a.solver,
        a.kernel,
        a.gravitational_constant,
    ));
    rep.detail(format!(
        "tree {:.3} s, walk {:.3} s, wall {:.3} s (with I/O)",
        stats.build_seconds,
        stats.walk_seconds,
        t0.elapsed().as_secs_f64()
    ));
    if let Some(o) = &a.output {
        rep.info(format!("wrote {}", o.display()));
    }
    Ok(())
}

/// `starsph gravity` as rank `comm.rank()` of `comm.size()`: rank 0 reads the input; the
/// smoothing lengths, when the input has none, come from the distributed density; the tree runs
/// on local essential trees ([`BarnesHut::compute_distributed`]), the direct sum passes the
/// sources rank by rank ([`DirectSum::accelerations_distributed`]); rank 0 writes the same bytes
/// as the single-process command.
pub(crate) fn gravity_on<C: Communicator>(comm: &C, a: &GravityArgs, rep: &Reporter) -> Result<()> {
    use starsph::distributed::{distributed_density_for, gather_density, gather_gravity, scatter};
    use starsph::kernel::WendlandC4;
    let t0 = Instant::now();
    let mut input = if comm.rank() == 0 {
        Some(read_gravity_input(a)?)
    } else {
        None
    };
    let mut flag = [u64::from(input.as_ref().is_some_and(|(_, has_h)| !has_h))];
    comm.all_reduce_sum_u64(&mut flag)?;
    let mut h_note = "h from the input";
    let located_here = |e: starsph::Error, input: &Option<(io::Input, bool)>| match input {
        Some((i, _)) => located(e, i, &a.input, "gravity"),
        None => anyhow::Error::new(e).context(format!("gravity on rank {}", comm.rank())),
    };
    if flag[0] > 0 {
        let share = scatter(comm, input.as_ref().map(|(i, _)| &i.particles))?;
        let leaf = starsph::tree::DEFAULT_LEAF_SIZE;
        let n = a.neighbours;
        let r = distributed_density_for(comm, a.kernel, &share, n, false, leaf)
            .map_err(|e| located_here(e, &input))?;
        let mut total = [input.as_ref().map_or(0, |(i, _)| i.particles.len() as u64)];
        comm.all_reduce_sum_u64(&mut total)?;
        if let (Some((h, rho, count)), Some((i, _))) =
            (gather_density(comm, &r, total[0] as usize)?, input.as_mut())
        {
            i.particles.smoothing_length = h;
            i.particles.density = rho;
            i.particles.neighbour_count = count;
            h_note = solved_h_note(i);
        }
    }
    let share = scatter(comm, input.as_ref().map(|(i, _)| &i.particles))?;
    let m = share.len();
    let first = share.indices.first().map_or(0, |&i| i as usize);
    let t1 = Instant::now();
    let g = a.gravitational_constant;
    let (x, mass, h) = (&share.positions, &share.masses, &share.smoothing_length);
    let mut rank_line = [0u64; 5];
    let (indices, acc, pot) = match a.solver {
        SolverKind::Tree => {
            let r = match a.kernel {
                KernelChoice::M4 | KernelChoice::M4Table => BarnesHut::new(M4, g, a.theta)
                    .compute_distributed(comm, x, mass, h, &share.indices),
                KernelChoice::WendlandC4 => BarnesHut::new(WendlandC4, g, a.theta)
                    .compute_distributed(comm, x, mass, h, &share.indices),
            }
            .map_err(|e| located_here(e, &input))?;
            let st = &r.stats;
            rank_line = [
                st.own as u64,
                st.remote_nodes as u64,
                st.remote_particles as u64,
                st.bytes_sent,
                t1.elapsed().as_secs_f64().to_bits(),
            ];
            (r.indices, r.acceleration, r.potential)
        }
        SolverKind::Direct => {
            let (mut acc, mut pot) = (vec![[0.0; 3]; m], vec![0.0; m]);
            match a.kernel {
                KernelChoice::M4 | KernelChoice::M4Table => DirectSum::new(M4, g)
                    .accelerations_distributed(comm, first, x, mass, h, &mut acc, &mut pot),
                KernelChoice::WendlandC4 => DirectSum::new(WendlandC4, g)
                    .accelerations_distributed(comm, first, x, mass, h, &mut acc, &mut pot),
            }
            .map_err(|e| located_here(e, &input))?;
            (share.indices.clone(), acc, pot)
        }
    };
    let stats = TreeGravityStats {
        walk_seconds: t1.elapsed().as_secs_f64(),
        ..Default::default()
    };
    let gathered = gather_gravity(comm, &indices, &acc, &pot)?;
    let mut send = vec![Vec::new(); comm.size()];
    send[0] = rank_line.to_vec();
    let lines = comm.all_to_all(send)?;
    let (Some((mut input, _)), Some((acc, pot))) = (input.take(), gathered) else {
        return Ok(());
    };
    input.particles.acceleration = acc;
    input.particles.potential = pot;
    // As the single-process solver: a result that is not finite is an error, never an output.
    const CAUSE: &str = "kernel-softened gravity of this particle set overflowed";
    starsph::particles::check_finite_vectors(
        ["ax", "ay", "az"],
        &input.particles.acceleration,
        CAUSE,
    )
    .and_then(|()| starsph::particles::check_finite("phi", &input.particles.potential, CAUSE))
    .map_err(|e| located(e, &input, &a.input, "gravity"))?;
    let threads = format!("{} ranks × {}", comm.size(), rayon::current_num_threads());
    finish_gravity(a, &input, h_note, &stats, &threads, t0, rep)?;
    if a.solver == SolverKind::Tree {
        for (r, l) in lines.iter().enumerate().filter(|(_, l)| l.len() == 5) {
            rep.detail(format!(
                "rank {r}: {} own particles, essential tree {} nodes and {} particles of other ranks, {} bytes sent, gravity {:.3} s",
                l[0], l[1], l[2], l[3], f64::from_bits(l[4])
            ));
        }
    }
    Ok(())
}

fn write_gravity(out: &Path, input: &io::Input, neighbours: usize) -> Result<()> {
    match Format::from_path(out) {
        Format::Sph => {
            let (mut header, cooling) = input.sph.clone().unwrap_or((SphHeader::default(), None));
            if input.sph.is_none() {
                header.nnopt =
                    i32::try_from(neighbours).context("N_N does not fit the header's i32")?;
            }
            sph::write(
                out,
                &SphSnapshot {
                    header,
                    particles: input.particles.clone(),
                    cooling,
                },
            )?;
        }
        Format::Text => io::atomic_write(out, |w| write_gravity_table_to(w, &input.particles))?,
    }
    Ok(())
}

/// `# x y z m h ax ay az phi`, one line per particle, reals as `%.17g`.
fn write_gravity_table_to<W: Write>(w: W, p: &starsph::Particles) -> std::io::Result<()> {
    let mut w = std::io::BufWriter::with_capacity(1 << 16, w);
    writeln!(w, "# x y z m h ax ay az phi")?;
    let mut line = String::with_capacity(200);
    for i in 0..p.len() {
        line.clear();
        let (x, a) = (p.position[i], p.acceleration[i]);
        for (k, v) in [
            x[0],
            x[1],
            x[2],
            p.mass[i],
            p.smoothing_length[i],
            a[0],
            a[1],
            a[2],
            p.potential[i],
        ]
        .into_iter()
        .enumerate()
        {
            if k > 0 {
                line.push(' ');
            }
            line.push_str(&text::format_g17(v));
        }
        writeln!(w, "{line}")?;
    }
    w.flush()
}

pub(crate) fn cmd_bench_gravity(a: BenchGravityArgs, rep: &Reporter) -> Result<()> {
    check_theta(a.theta)?;
    if a.bench.repeat == 0 {
        bail!("--repeat must be at least 1");
    }
    crate::check_particles_flag("--particles", a.particles)?;
    crate::check_repeat(a.bench.repeat)?;
    let pool = thread_pool(a.threads)?;
    let threads = pool.current_num_threads();
    let mut p = polytrope_n1(a.particles, a.bench.seed)?;
    let n = p.len();
    starsph::smoothing::check_neighbour_number(a.neighbours, n)?;
    rep.info(format!(
        "bench gravity: {n} particles of an n = 1 polytrope, θ = {}, N_N = {}, {threads} thread(s), best of {}",
        a.theta, a.neighbours, a.bench.repeat
    ));
    p.smoothing_length = pool.install(|| -> starsph::Result<Vec<f64>> {
        let tree = Tree::build(&p.position)?;
        exact_smoothing_lengths(&tree, a.neighbours, 2.0)
    })?;
    let solver = BarnesHut {
        leaf_size: a.leaf_size,
        group_size: a.group_size,
        conserve_momentum: !a.no_momentum_correction,
        ..BarnesHut::new(M4, 1.0, a.theta)
    };
    // One workspace across the repeats, as a run keeps it across steps: the repeats after the
    // first time the steady state.
    let mut workspace = GravityWorkspace::default();
    let mut best: Option<TreeGravityStats> = None;
    for _ in 0..a.bench.repeat {
        let s = pool.install(|| {
            solver.compute_in(
                &mut workspace,
                &p.position,
                &p.mass,
                &p.smoothing_length,
                &mut p.acceleration,
                &mut p.potential,
            )
        })?;
        match best {
            Some(b) if b.total_seconds() <= s.total_seconds() => {}
            _ => best = Some(s),
        }
    }
    let best = best.unwrap_or_default();
    // The error against the direct sum: on every particle with --direct, else on a random sample.
    let direct = DirectSum::default();
    let (direct_targets, direct_seconds, rms_error) = if a.direct {
        let mut acc = vec![[0.0; 3]; n];
        let mut pot = vec![0.0; n];
        let t0 = Instant::now();
        pool.install(|| {
            direct.accelerations(
                &p.position,
                &p.mass,
                &p.smoothing_length,
                &mut acc,
                &mut pot,
            )
        })?;
        let s = t0.elapsed().as_secs_f64();
        (n, Some(s), Some(rms_relative_error(&p.acceleration, &acc)?))
    } else if a.targets > 0 {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(a.bench.seed ^ 0x6ea1);
        let sample: Vec<usize> = (0..a.targets)
            .map(|_| ((rng.uniform_f64() * n as f64) as usize).min(n - 1))
            .collect();
        let mut acc = vec![[0.0; 3]; sample.len()];
        let mut pot = vec![0.0; sample.len()];
        let t0 = Instant::now();
        pool.install(|| {
            direct.accelerations_at(
                &sample,
                &p.position,
                &p.mass,
                &p.smoothing_length,
                &mut acc,
                &mut pot,
            )
        })?;
        let s = t0.elapsed().as_secs_f64();
        let tree_acc: Vec<[f64; 3]> = sample.iter().map(|&i| p.acceleration[i]).collect();
        (
            sample.len(),
            Some(s),
            Some(rms_relative_error(&tree_acc, &acc)?),
        )
    } else {
        (0, None, None)
    };
    let total = best.total_seconds();
    let us_core = |s: f64| s * 1e6 * threads as f64 / n as f64;
    let per_particle = |c: u64| c as f64 / n as f64;
    let e_pot = potential_energy(&p.mass, &p.potential)?;
    let rss = peak_rss_bytes();
    outln!("particles            {n}");
    outln!("threads              {threads}");
    outln!("theta                {}", a.theta);
    outln!(
        "tree build           {:.4} s  ({:.3} µs/particle/core)",
        best.build_seconds,
        us_core(best.build_seconds)
    );
    outln!(
        "walk + forces        {:.4} s  ({:.3} µs/particle/core)",
        best.walk_seconds,
        us_core(best.walk_seconds)
    );
    outln!(
        "tree total           {total:.4} s  ({:.3} µs/particle/core, {:.3e} particles/s/core)",
        us_core(total),
        n as f64 / (total * threads as f64)
    );
    outln!(
        "interactions         {:.0} cells + {:.0} far + {:.0} near per particle ({:.0} of them softened)",
        per_particle(best.cell_interactions),
        per_particle(best.far_interactions),
        per_particle(best.near_interactions),
        per_particle(best.softened_interactions)
    );
    outln!("E_pot                {e_pot:.9e} (analytic −0.75 for the continuous polytrope)");
    // |Σ m a| / Σ m |a|: zero to round-off with the momentum correction.
    let (mut net, mut scale) = ([0.0f64; 3], 0.0f64);
    for (m, acc) in p.mass.iter().zip(&p.acceleration) {
        for k in 0..3 {
            net[k] += m * acc[k];
        }
        scale += m * (acc[0] * acc[0] + acc[1] * acc[1] + acc[2] * acc[2]).sqrt();
    }
    let net_force = (net[0] * net[0] + net[1] * net[1] + net[2] * net[2]).sqrt() / scale;
    outln!(
        "net force            {net_force:.3e} (|Σ m a| / Σ m |a|; momentum correction {})",
        if solver.conserve_momentum {
            "on"
        } else {
            "off"
        }
    );
    if let (Some(s), Some(e)) = (direct_seconds, rms_error) {
        outln!("direct sum           {s:.4} s for {direct_targets} target(s)");
        outln!("rms relative error   {e:.3e} (|Δa|/|a| against the direct sum)");
    }
    if let Some(r) = rss {
        outln!(
            "peak memory          {:.1} MiB ({:.0} bytes/particle, whole process)",
            r as f64 / 1048576.0,
            r as f64 / n as f64
        );
    }
    if a.bench.json {
        let opt = |v: Option<f64>| v.map_or("null".to_string(), |x| x.to_string());
        let mut w = std::io::stdout().lock();
        writeln!(
            w,
            "{{\"particles\":{n},\"threads\":{threads},\"theta\":{},\"neighbours\":{},\"leaf_size\":{},\"group_size\":{},\"repeat\":{},\"build_seconds\":{},\"walk_seconds\":{},\"tree_seconds\":{total},\"us_per_particle_per_core\":{},\"cell_interactions\":{},\"far_interactions\":{},\"near_interactions\":{},\"softened_interactions\":{},\"direct_targets\":{direct_targets},\"direct_seconds\":{},\"rms_error\":{},\"potential_energy\":{e_pot},\"net_force\":{net_force},\"momentum_correction\":{},\"peak_rss_bytes\":{}}}",
            a.theta,
            a.neighbours,
            a.leaf_size,
            a.group_size,
            a.bench.repeat,
            best.build_seconds,
            best.walk_seconds,
            us_core(total),
            best.cell_interactions,
            best.far_interactions,
            best.near_interactions,
            best.softened_interactions,
            opt(direct_seconds),
            opt(rms_error),
            solver.conserve_momentum,
            rss.map_or("null".to_string(), |r| r.to_string())
        )?;
    }
    Ok(())
}
