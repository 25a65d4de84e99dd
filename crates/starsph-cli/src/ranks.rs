//! `starsph density` on several ranks: under `mpirun` (a build with the `mpi` feature) or on
//! in-process ranks (`--ranks K`, threads of this process, the same algorithm and messages). Rank 0
//! reads the input, scatters it, gathers the results and writes the output, byte-identical to the
//! single-process command's; every rank computes its part with the library's
//! [`starsph::distributed`].

use anyhow::{Context, Result};
use starsph::comm::Communicator;
use starsph::distributed::{
    distributed_density_for, gather_density, scatter, RankDensity, RankStats,
};
use starsph::pipeline::DensityTimings;
use starsph::tree::DEFAULT_LEAF_SIZE;
use std::time::Instant;

use crate::{options, read_particles, stdio, summary, text, write_output};
use crate::{DensityArgs, Reporter};

/// Runs a command as `f` on `k` in-process ranks (`--ranks K`) with `threads` worker threads;
/// the error of a failed rank (the one that failed on its own, not one that saw the group break).
pub(crate) fn in_process<F>(k: usize, threads: Option<usize>, f: F) -> Result<()>
where
    F: Fn(&starsph::comm::InProcess) -> Result<()> + Sync,
{
    if k == 0 {
        anyhow::bail!("--ranks must be at least 1");
    }
    global_threads(threads)?;
    let results = starsph::comm::run_ranks(k, |c| f(&c))?;
    let mut errors: Vec<anyhow::Error> = results.into_iter().filter_map(|r| r.err()).collect();
    let own = errors.iter().position(|e| {
        !matches!(
            e.downcast_ref::<starsph::Error>(),
            Some(starsph::Error::Communication { .. })
        )
    });
    match own {
        Some(i) => Err(errors.swap_remove(i)),
        None => errors.into_iter().next().map_or(Ok(()), Err),
    }
}

/// Sets the threads of the global pool, the one every rank computes on: the communication stays on
/// the rank's own thread (MPI's "funneled" level), the work goes to the pool.
pub(crate) fn global_threads(threads: Option<usize>) -> Result<()> {
    if threads == Some(0) {
        anyhow::bail!("--threads must be at least 1");
    }
    let mut b = rayon::ThreadPoolBuilder::new();
    if let Some(t) = threads {
        b = b.num_threads(t);
    }
    b.build_global().context("cannot start the worker threads")
}

/// Runs the density command of `a` as rank `comm.rank()` of `comm.size()`.
pub(crate) fn density_on<C: Communicator>(comm: &C, a: &DensityArgs, rep: &Reporter) -> Result<()> {
    let rank0 = comm.rank() == 0;
    let opts = options(&a.physics);
    let t0 = Instant::now();
    let mut input = if rank0 {
        if a.output.is_none() {
            stdio::check_stdout()?;
        }
        let input = read_particles(&a.input, opts.fixed_h)?;
        input
            .particles
            .validate(opts.fixed_h)
            .map_err(|e| crate::located(e, &input, &a.input, "density"))?;
        Some(input)
    } else {
        None
    };
    let share = scatter(comm, input.as_ref().map(|i| &i.particles))?;
    let run = || {
        distributed_density_for(
            comm,
            opts.kernel,
            &share,
            opts.neighbours,
            opts.fixed_h,
            DEFAULT_LEAF_SIZE,
        )
    };
    let result: RankDensity = match (run(), &input) {
        (Ok(r), _) => r,
        (Err(e), Some(input)) => return Err(crate::located(e, input, &a.input, "density")),
        (Err(e), None) => {
            return Err(anyhow::Error::new(e).context(format!("density on rank {}", comm.rank())))
        }
    };
    let n = input.as_ref().map_or(0, |i| i.particles.len());
    let mut total = [n as u64];
    comm.all_reduce_sum_u64(&mut total)?;
    let gathered = gather_density(comm, &result, total[0] as usize)?;
    let stats = gather_stats(comm, &result.stats)?;
    let (Some(mut input), Some((h, rho, count))) = (input.take(), gathered) else {
        return Ok(());
    };
    let p = &mut input.particles;
    p.smoothing_length = h;
    p.density = rho;
    p.neighbour_count = count;
    match &a.output {
        Some(out) => write_output(out, &input, &opts)
            .with_context(|| format!("cannot write {}", out.display()))?,
        None => stdio::write_stdout(|w| text::write_density_table_to(w, &input.particles))?,
    }
    let compute = stats.iter().map(|s| s.compute_seconds).fold(0.0, f64::max);
    let timings = DensityTimings {
        density_seconds: compute,
        ..Default::default()
    };
    summary(
        rep,
        &input.particles,
        &opts,
        &timings,
        rayon::current_num_threads(),
        t0.elapsed().as_secs_f64(),
        a.output.as_deref(),
    );
    rep.info(format!(
        "{} ranks × {} thread(s)",
        comm.size(),
        rayon::current_num_threads()
    ));
    for (r, s) in stats.iter().enumerate() {
        rep.detail(format!(
            "rank {r}: subtrees {}..{} of {}, {} own particles, halo {} (h solve {}, {} solved again), {} bytes sent, compute {:.3} s, communication {:.3} s (decomposition {:.3} s, h {:.3} s, density {:.3} s)",
            s.subtrees.start,
            s.subtrees.end,
            1usize << s.cut_depth,
            s.own,
            s.halo,
            s.h_halo,
            s.h_retried,
            s.bytes_sent,
            s.compute_seconds,
            s.communication_seconds,
            s.decomposition_seconds,
            s.h_seconds,
            s.density_seconds
        ));
    }
    Ok(())
}

/// Every rank's statistics on rank 0 (rank order); empty elsewhere.
fn gather_stats<C: Communicator>(comm: &C, s: &RankStats) -> Result<Vec<RankStats>> {
    let mut send = vec![Vec::new(); comm.size()];
    send[0] = vec![
        s.subtrees.start as u64,
        s.subtrees.end as u64,
        u64::from(s.cut_depth),
        s.own as u64,
        s.h_halo as u64,
        s.halo as u64,
        s.bytes_sent,
        s.compute_seconds.to_bits(),
        s.communication_seconds.to_bits(),
        s.h_retried as u64,
        s.decomposition_seconds.to_bits(),
        s.h_seconds.to_bits(),
        s.density_seconds.to_bits(),
    ];
    let got = comm.all_to_all(send)?;
    Ok(got
        .into_iter()
        .filter(|v| v.len() == 13)
        .map(|v| RankStats {
            subtrees: v[0] as usize..v[1] as usize,
            cut_depth: v[2] as u32,
            own: v[3] as usize,
            h_halo: v[4] as usize,
            halo: v[5] as usize,
            bytes_sent: v[6],
            compute_seconds: f64::from_bits(v[7]),
            communication_seconds: f64::from_bits(v[8]),
            h_retried: v[9] as usize,
            decomposition_seconds: f64::from_bits(v[10]),
            h_seconds: f64::from_bits(v[11]),
            density_seconds: f64::from_bits(v[12]),
        })
        .collect())
}

/// The whole program as one process of an MPI job (a build with the `mpi` feature started by a
/// launcher): MPI initialised, the command run as this rank, the exit code returned. Only rank 0
/// reports progress. With one process every command runs as without MPI; with several, the
/// commands that are distributed (`run`, `density`, `gravity`) run on all of them and the others are refused. An
/// error on any rank prints its message (with the rank) and aborts the whole job, so that no
/// process waits forever for one that has stopped.
#[cfg(feature = "mpi")]
pub(crate) fn mpi_main(cli: crate::Cli) -> i32 {
    use starsph::mpi_comm::MpiCommunicator;
    let world = match MpiCommunicator::initialize() {
        Ok(w) => w,
        Err(e) => {
            stdio::err_line(&format!("error: cannot start MPI: {e}"));
            return 1;
        }
    };
    let (rank, size) = (world.rank(), world.size());
    let rep = Reporter {
        quiet: cli.quiet || rank != 0,
        verbose: cli.verbose,
    };
    let result = match cli.command {
        _ if size == 1 => crate::dispatch(cli.command, &rep),
        crate::Command::Density(a) if a.ranks.is_none() => global_threads(a.physics.threads)
            .and_then(|()| density_on(&world, &a, &rep))
            .and_then(|()| match stdio::take_stdout_failure() {
                Some(e) => Err(e.into()),
                None => Ok(()),
            }),
        crate::Command::Gravity(a) if a.ranks.is_none() => global_threads(a.threads)
            .and_then(|()| crate::gravity_cmd::gravity_on(&world, &a, &rep))
            .and_then(|()| match stdio::take_stdout_failure() {
                Some(e) => Err(e.into()),
                None => Ok(()),
            }),
        crate::Command::Run(a) if a.ranks.is_none() => {
            global_threads(a.threads).and_then(|()| run_on(&world, &a, &rep))
        }
        crate::Command::Density(_) | crate::Command::Gravity(_) | crate::Command::Run(_)
            if rank == 0 =>
        {
            Err(anyhow::anyhow!(
            "--ranks runs in-process ranks; under mpirun the processes are the ranks: drop --ranks"
        ))
        }
        _ if rank != 0 => {
            // Rank 0 says why and aborts the job; this one waits for that.
            let _ = world.barrier();
            return 1;
        }
        _ => Err(anyhow::anyhow!(
            "started as one of {size} MPI processes, but only `starsph run`, `starsph density` \
             and `starsph gravity` run distributed so far: start this command without mpirun \
             (its threads use every core)"
        )),
    };
    match result {
        Ok(()) => 0,
        Err(e) => {
            let code = stdio::exit_code(&e);
            if size > 1 {
                stdio::err_line(&format!("error (rank {rank} of {size}): {e:#}"));
                world.abort(code)
            }
            stdio::err_line(&format!("error: {e:#}"));
            code
        }
    }
}

/// Runs `starsph run` of `a` as rank `comm.rank()` of `comm.size()`: rank 0 sets up, shows the
/// progress and writes every file; with `-v`, one line per rank on the last step's decomposition
/// and the whole run's traffic and times.
pub(crate) fn run_on<C: Communicator>(comm: &C, a: &crate::RunArgs, rep: &Reporter) -> Result<()> {
    let rank0 = comm.rank() == 0;
    let quiet = Reporter {
        quiet: rep.quiet || !rank0,
        verbose: if rank0 { rep.verbose } else { 0 },
    };
    let setup = crate::run_setup(a, &quiet)?;
    let end = setup.params.run.end_time;
    let pb = crate::run_progress(&quiet);
    let t0 = Instant::now();
    // As in one process: with checkpoints, SIGINT and SIGTERM stop the run between two steps
    // (on every rank at the same step), after a checkpoint.
    let checkpoints = setup.params.run.checkpoint_interval > 0.0;
    let result = starsph::distributed_run::run_distributed(
        comm,
        &setup.params,
        &setup.base,
        &setup.out,
        &setup.options,
        || stdio::stop_requested().is_some(),
        |time, step| {
            stdio::defer_signals(checkpoints);
            crate::show_progress(&pb, end, time, step)
        },
    );
    stdio::defer_signals(false);
    let (summary, stats) = result.with_context(|| {
        format!(
            "run of {} (rank {} of {})",
            a.params.display(),
            comm.rank(),
            comm.size()
        )
    })?;
    pb.finish_and_clear();
    let s = &stats;
    let mut send = vec![Vec::new(); comm.size()];
    send[0] = vec![
        s.own as u64,
        s.halo as u64,
        s.gradh_halo as u64,
        s.gravity_nodes as u64,
        s.gravity_particles as u64,
        s.bytes_sent,
        s.compute_seconds.to_bits(),
        s.communication_seconds.to_bits(),
        s.gravity_seconds.to_bits(),
        s.evaluations,
        s.decomposition_seconds.to_bits(),
        s.smoothing_seconds.to_bits(),
        s.passes_seconds.to_bits(),
    ];
    let lines = comm.all_to_all(send)?;
    if !rank0 {
        return Ok(());
    }
    crate::report_resume_and_stop(rep, &summary, &setup.out, &a.params);
    crate::report_run(rep, &summary, &setup.out, t0.elapsed().as_secs_f64());
    for (r, v) in lines.iter().enumerate().filter(|(_, v)| v.len() == 13) {
        let per = v[9].max(1);
        let each = |k: usize| f64::from_bits(v[k]) / per as f64;
        rep.detail(format!(
            "rank {r}: last step {} own particles, halo {} (grad-h lists {}), essential tree {} nodes and {} particles; per step {} bytes sent, compute {:.4} s, communication {:.4} s (decomposition {:.4} s, smoothing lengths {:.4} s, passes {:.4} s), gravity {:.4} s ({} rate evaluations)",
            v[0],
            v[1],
            v[2],
            v[3],
            v[4],
            v[5] / per,
            each(6),
            each(7),
            each(10),
            each(11),
            each(12),
            each(8),
            v[9]
        ));
    }
    Ok(())
}
