//! The library's error type: one enum with a variant per kind of failure, each naming what failed
//! (the file, line, record, particle or parameter) so that the CLI can print it as it is.

use std::path::PathBuf;

/// Everything the library can fail with.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// An operating-system error while reading or writing `path`. The OS error is part of the
    /// message (and deliberately not also a `source`, so that a printed error chain says it once).
    #[error("{}: {error}", path.display())]
    Io {
        /// The file involved.
        path: PathBuf,
        /// The underlying error.
        error: std::io::Error,
    },
    /// A text file could not be parsed at `line` (1-based).
    #[error("{}: line {line}: {message}", path.display())]
    Parse {
        /// The file involved.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong with it.
        message: String,
    },
    /// An HDF5 file lacks an object, or holds one of the wrong type or shape (`object` is the
    /// dataset, group or attribute path inside the file, `/PartType0/Density` say).
    #[error("{}: {object}: {message}", path.display())]
    Hdf5 {
        /// The file involved.
        path: PathBuf,
        /// The object inside it (a dataset, group or attribute), or `/` for the file itself.
        object: String,
        /// What is wrong with it.
        message: String,
    },
    /// A binary file is truncated or inconsistent at `record` (1-based Fortran record number).
    #[error("{}: record {record}: {message}", path.display())]
    Record {
        /// The file involved.
        path: PathBuf,
        /// 1-based record number (record 1 is the header).
        record: usize,
        /// What is wrong with it.
        message: String,
    },
    /// A file as a whole is unusable (empty, wrong format, ...).
    #[error("{}: {message}", path.display())]
    File {
        /// The file involved.
        path: PathBuf,
        /// What is wrong with it.
        message: String,
    },
    /// A particle carries a value that the physics cannot accept (NaN, m ≤ 0, h ≤ 0, ...).
    #[error("particle {index} (0-based): {field} = {}: {reason}", shown(*value))]
    InvalidParticle {
        /// 0-based particle index in input order.
        index: usize,
        /// The offending field (`x`, `m`, `h`, ...).
        field: &'static str,
        /// Its value.
        value: f64,
        /// Why it is rejected.
        reason: &'static str,
    },
    /// A point mass's field is out of range.
    #[error("point mass {index} (0-based, among the point masses): {field} = {}: {reason}", shown(*value))]
    InvalidPointMass {
        /// 0-based index among the point masses.
        index: usize,
        /// The offending field (`x`, `m`, `h`, `accretion_radius`, ...).
        field: &'static str,
        /// Its value.
        value: f64,
        /// Why it is rejected.
        reason: &'static str,
    },
    /// Too few particles for the requested neighbour number.
    #[error("{particles} particles cannot give each one {neighbours} neighbours (N_N = {neighbours} needs at least {needed} particles)")]
    TooFewParticles {
        /// Particles available.
        particles: usize,
        /// Requested N_N.
        neighbours: usize,
        /// Minimum particle count.
        needed: usize,
    },
    /// A parameter is out of range or inconsistent.
    #[error("parameter {name}: {message}")]
    InvalidParameter {
        /// Name of the parameter as the user spells it.
        name: String,
        /// What is wrong with it.
        message: String,
    },
    /// A run produced a value that is not finite.
    #[error("step {step}: particle {index} (0-based) has {field} = {}; the run stops here (outputs written so far are intact)", shown(*value))]
    Diverged {
        /// The step that produced it (1-based).
        step: u64,
        /// 0-based particle index.
        index: usize,
        /// The field (`x`, `vx`, `u`, `rho`, ...).
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// A generated particle set fails a check made before any run (`check`: `finite`, `mass`,
    /// `radius`, `coincident`, …).
    #[error("set-up check '{check}' failed: {message}")]
    SetupCheck {
        /// Which check failed.
        check: &'static str,
        /// What was found.
        message: String,
    },
    /// A computed output is not finite (NaN or ±inf): the command stops instead of writing it.
    #[error("particle {index} (0-based): computed {field} = {} is not finite ({cause})", shown(*value))]
    NonFinite {
        /// 0-based particle index.
        index: usize,
        /// The output field (`ax`, `phi`, `rho`, `h`, ...).
        field: &'static str,
        /// Its value.
        value: f64,
        /// What computed it, and what to try.
        cause: &'static str,
    },
    /// An error about one particle of an input file, with the place in the file it came from.
    #[error("{}, {place}: {error}", path.display())]
    InFile {
        /// The file the particle was read from.
        path: PathBuf,
        /// Where in it: `line L` of a text table, `record R` of a `.sph` file.
        place: String,
        /// The error about the particle.
        error: Box<Error>,
    },
    /// Arrays passed together have different lengths (a programming error in the caller).
    #[error("length mismatch: {what} has {found} entries, expected {expected}")]
    LengthMismatch {
        /// Which array.
        what: &'static str,
        /// Its length.
        found: usize,
        /// The expected length.
        expected: usize,
    },
    /// An output would be written over one of the command's own inputs.
    #[error("{}: this output is the input {}; writing it would destroy the input (choose another output)", output.display(), input.display())]
    OutputIsInput {
        /// The output.
        output: PathBuf,
        /// The input it is.
        input: PathBuf,
    },
    /// A run's output folder already holds the outputs of an earlier run, and replacing them was
    /// not asked for.
    #[error("{}: the folder holds outputs of an earlier run ({found}); choose another folder, or delete them first with `starsph run --overwrite`", folder.display())]
    OutputFolderInUse {
        /// The folder.
        folder: PathBuf,
        /// The outputs found there (a few names and a count).
        found: String,
    },
    /// The checkpoint in a run's output folder was made with other parameters.
    #[error("{}: this checkpoint is of a run with other parameters ({difference}); to start this run afresh there, delete its outputs with `starsph run --overwrite`, or choose another folder", path.display())]
    CheckpointMismatch {
        /// The checkpoint.
        path: PathBuf,
        /// The first differing parameter and its two values, or "the parameters differ".
        difference: String,
    },
    /// A parameter asks for more than a budget allows: more memory than the limit
    /// ([`crate::budget`]), more snapshots than `run.max_snapshots`, more bins or iterations than
    /// the program bounds. The message says what it needs and what is allowed.
    #[error("{name} = {value} {message}")]
    Budget {
        /// The parameter as the user spells it (`initial.particles`, `--bins`, …).
        name: String,
        /// Its value as given.
        value: String,
        /// What it needs, the limit, and how to raise it.
        message: String,
    },
    /// A collective operation between ranks failed: a rank left the group or called another
    /// operation, the ranks passed inconsistent buffers, or a lock was poisoned by a panic.
    #[error("communication between ranks failed: {message}")]
    Communication {
        /// What went wrong, naming the operation and the rank.
        message: String,
    },
}

/// A value as an error message shows it: as Rust prints it (shortest round trip) between 10⁻⁶
/// and 10¹⁶ in magnitude, in exponent form beyond (`1e160`, not 161 digits). Every message that
/// quotes a number read from an input uses it, so that no value makes a message long.
pub fn shown(v: f64) -> String {
    let a = v.abs();
    if v == 0.0 || !v.is_finite() || (1e-6..1e16).contains(&a) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

/// `Result` with the library's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Checks that each `(name, length)` has `expected` entries; the error names the first that does
/// not.
pub fn check_lengths(expected: usize, lengths: &[(&'static str, usize)]) -> Result<()> {
    match lengths.iter().find(|&&(_, found)| found != expected) {
        Some(&(what, found)) => Err(Error::LengthMismatch {
            what,
            found,
            expected,
        }),
        None => Ok(()),
    }
}

impl Error {
    /// Wraps an I/O error with the path it concerns.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            error: source,
        }
    }
}

impl Error {
    /// This error with the particle index of [`Error::InvalidParticle`] and [`Error::NonFinite`]
    /// mapped through `index` (a local index `i` becomes `index[i]`, e.g. the original index of a
    /// rank's particle `i`); other errors unchanged.
    pub fn with_particle_index(self, index: &[u32]) -> Error {
        let map = |i: usize| index.get(i).map_or(i, |&o| o as usize);
        match self {
            Error::InvalidParticle {
                index: i,
                field,
                value,
                reason,
            } => Error::InvalidParticle {
                index: map(i),
                field,
                value,
                reason,
            },
            Error::NonFinite {
                index: i,
                field,
                value,
                cause,
            } => Error::NonFinite {
                index: map(i),
                field,
                value,
                cause,
            },
            e => e,
        }
    }
}
