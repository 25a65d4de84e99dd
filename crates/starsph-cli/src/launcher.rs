//! Started by an MPI launcher? `starsph` runs as one process (its threads use every core of the
//! machine); started by `mpirun -np K` with K > 1 it would run K identical copies of the same job
//! into the same output files. [`check_single_process`] stops such a start with an error before
//! any work.
//!
//! The launchers announce the job's size in the environment of every process they start: Open MPI
//! (`OMPI_COMM_WORLD_SIZE`), MPICH and Intel MPI through the Hydra process manager (`PMI_SIZE`,
//! `MPI_LOCALNRANKS`). Slurm's variables are not read: `SLURM_NTASKS` is set for every command of a
//! batch script, also for one run without `srun`.

/// The environment variables read, in order; the first that holds a number decides.
pub(crate) const SIZE_VARIABLES: [&str; 3] =
    ["OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "MPI_LOCALNRANKS"];

/// The number of processes an MPI launcher started this one among, with the variable that says
/// so; `None` outside a launcher (or when the variable is not a number).
pub(crate) fn launcher_size(get: impl Fn(&str) -> Option<String>) -> Option<(&'static str, u64)> {
    SIZE_VARIABLES.iter().find_map(|&name| {
        get(name)
            .and_then(|v| v.trim().parse::<u64>().ok())
            .map(|size| (name, size))
    })
}

/// An error when this process is one of several that an MPI launcher started.
pub(crate) fn check_single_process() -> anyhow::Result<()> {
    match launcher_size(|name| std::env::var(name).ok()) {
        Some((name, size)) if size > 1 => anyhow::bail!(
            "started by an MPI launcher as one of {size} processes ({name} = {size}), but this \
             starsph runs as a single process (its threads use every core): {size} copies would \
             run the same job into the same outputs. Start it without mpirun (or with -np 1)"
        ),
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn size_read_from_the_first_launcher_variable_that_holds_a_number() {
        let env = |pairs: &'static [(&'static str, &'static str)]| {
            move |name: &str| {
                pairs
                    .iter()
                    .find(|(k, _)| *k == name)
                    .map(|(_, v)| v.to_string())
            }
        };
        assert_eq!(launcher_size(env(&[])), None);
        assert_eq!(
            launcher_size(env(&[("OMPI_COMM_WORLD_SIZE", "4")])),
            Some(("OMPI_COMM_WORLD_SIZE", 4))
        );
        assert_eq!(
            launcher_size(env(&[("PMI_SIZE", " 2 "), ("MPI_LOCALNRANKS", "8")])),
            Some(("PMI_SIZE", 2))
        );
        assert_eq!(
            launcher_size(env(&[("OMPI_COMM_WORLD_SIZE", "x"), ("PMI_SIZE", "3")])),
            Some(("PMI_SIZE", 3))
        );
        assert_eq!(launcher_size(env(&[("SLURM_NTASKS", "16")])), None);
    }
}
