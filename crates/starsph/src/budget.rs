//! Memory budget: how many bytes a particle set needs, and the limit a set-up must stay under.
//!
//! Every generator that takes a particle count or a resolution checks its count against a
//! [`MemoryBudget`] before it allocates or searches, so that a parameter too large for the machine
//! is an error naming the key ([`Error::Budget`]) instead of an abort in the allocator or hours of
//! work.
//!
//! ## The estimate
//! A run holds the [`Particles`](crate::particles::Particles) store (three `Vec3` and eight `f64`
//! arrays, an `i32` and a `u32`: 144 bytes a particle), the step's work arrays (half-step
//! velocities and energies, previous accelerations, pressures, sound speeds, Ω, ζ, …), the tree
//! (order, rank, leaf lists, boxes) and the neighbour caches of the pair loops. The peak resident
//! memory of `starsph run` (one thread, N_N = 48, less that of a 500-particle run) measured about
//! 1.25 kB per particle for a self-gravitating grad-h star (an n = 1.5 polytrope of 20 000
//! particles) and about 1.1 kB for the periodic gather-scatter Sedov blast (32 000 particles, its
//! periodic images included). [`BYTES_PER_PARTICLE`] is 2 KiB: above every measurement, so that
//! the check errs on the side of refusing.
//!
//! ## The limit
//! The process-wide limit ([`MemoryBudget::process`]) is, in order of precedence:
//! 1. the value set by [`set_process_limit`] (the command line's `--max-memory`);
//! 2. the environment variable [`ENV_VAR`] (`STARSPH_MAX_MEMORY`);
//! 3. the memory available now (`MemAvailable` of `/proc/meminfo`, read once per process);
//! 4. [`FALLBACK_LIMIT`] (8 GiB) where that cannot be read.
//!
//! Sizes are written as a whole number of bytes or with a suffix K, M, G or T (powers of 1024;
//! `KiB`, `KB`, … are read the same), e.g. `512M`, `1.5G`. Library callers that need their own
//! limit (tests among them) build one with [`MemoryBudget::new`] and pass it explicitly, so that no
//! process-wide state is touched.
//!
//! Besides memory, no set may hold more than [`MAX_PARTICLES`] particles: the tree indexes
//! particles with 32-bit integers.

use crate::error::{Error, Result};
use std::fmt::Display;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::OnceLock;

/// Bytes of memory counted for each particle of a run (see the module docs for the measurements
/// behind it).
pub const BYTES_PER_PARTICLE: u64 = 2048;

/// The limit where neither a setting nor the available memory is known: 8 GiB.
pub const FALLBACK_LIMIT: u64 = 8 << 30;

/// The most particles any set may hold: the tree indexes them with `u32`.
pub const MAX_PARTICLES: u64 = u32::MAX as u64;

/// The environment variable that sets the process-wide limit (bytes, suffixes K, M, G, T).
pub const ENV_VAR: &str = "STARSPH_MAX_MEMORY";

/// What to tell the user to change to raise a limit.
const RAISE: &str = "set STARSPH_MAX_MEMORY or --max-memory to raise the limit";

/// The limit set by [`set_process_limit`]; 0 when none has been set.
static PROCESS_LIMIT: AtomicU64 = AtomicU64::new(0);

/// Where a budget's limit comes from (it is named in the error).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LimitSource {
    /// Given to [`MemoryBudget::new`].
    Explicit,
    /// Set by [`set_process_limit`] (`--max-memory`).
    Flag,
    /// The environment variable [`ENV_VAR`].
    Environment,
    /// The memory available (`MemAvailable`).
    Available,
    /// [`FALLBACK_LIMIT`].
    Fallback,
}

/// A limit on the memory that a particle set may need.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MemoryBudget {
    limit: u64,
    source: LimitSource,
}

impl MemoryBudget {
    /// A budget of `limit_bytes` bytes.
    pub fn new(limit_bytes: u64) -> Self {
        MemoryBudget {
            limit: limit_bytes,
            source: LimitSource::Explicit,
        }
    }

    /// The process-wide budget (see the module docs for the order of precedence).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `STARSPH_MAX_MEMORY` when the variable is set but is not
    /// a size.
    pub fn process() -> Result<Self> {
        let set = PROCESS_LIMIT.load(Ordering::Relaxed);
        if set > 0 {
            return Ok(MemoryBudget {
                limit: set,
                source: LimitSource::Flag,
            });
        }
        if let Some(text) = std::env::var_os(ENV_VAR) {
            let text = text.to_string_lossy();
            let limit = parse_bytes(&text).map_err(|message| Error::InvalidParameter {
                name: ENV_VAR.into(),
                message: format!("'{text}': {message}"),
            })?;
            return Ok(MemoryBudget {
                limit,
                source: LimitSource::Environment,
            });
        }
        static AVAILABLE: OnceLock<Option<u64>> = OnceLock::new();
        Ok(
            match *AVAILABLE.get_or_init(|| {
                let text = std::fs::read_to_string("/proc/meminfo").ok()?;
                mem_available(&text)
            }) {
                Some(limit) => MemoryBudget {
                    limit,
                    source: LimitSource::Available,
                },
                None => MemoryBudget {
                    limit: FALLBACK_LIMIT,
                    source: LimitSource::Fallback,
                },
            },
        )
    }

    /// The limit in bytes.
    pub fn limit(&self) -> u64 {
        self.limit
    }

    /// Where the limit comes from.
    pub fn source(&self) -> LimitSource {
        self.source
    }

    /// Checks that `particles` particles, set by the parameter `name` whose value is `value`,
    /// fit: at most [`MAX_PARTICLES`], and [`particle_bytes`] of them within the limit. `particles`
    /// is a float so that a count computed from a resolution cannot overflow before it is checked.
    ///
    /// # Errors
    /// [`Error::Budget`] naming `name`, with the count, the bytes needed and the limit.
    pub fn check_particles(&self, name: &str, value: &dyn Display, particles: f64) -> Result<()> {
        let value = value.to_string();
        // Say how many particles when the parameter is not itself the count.
        let (subject, verb) = if value == format!("{particles}") {
            (String::new(), "needs")
        } else {
            (
                format!("makes about {} particles, which ", format_count(particles)),
                "need",
            )
        };
        if !(particles <= MAX_PARTICLES as f64) {
            return Err(Error::Budget {
                name: name.into(),
                value,
                message: format!(
                    "{subject}is more than the {MAX_PARTICLES} particles the tree can index"
                ),
            });
        }
        let bytes = particle_bytes(particles);
        if bytes > self.limit as f64 {
            return Err(Error::Budget {
                name: name.into(),
                value,
                message: format!(
                    "{subject}{verb} about {}, more than {} ({RAISE})",
                    format_bytes(bytes),
                    self.describe()
                ),
            });
        }
        Ok(())
    }

    /// Checks that `bytes` bytes, asked for by the parameter `name` whose value is `value`, fit in
    /// the limit.
    ///
    /// # Errors
    /// [`Error::Budget`] naming `name`, with the bytes needed and the limit.
    pub fn check_bytes(&self, name: &str, value: &dyn Display, bytes: f64) -> Result<()> {
        if bytes <= self.limit as f64 {
            return Ok(());
        }
        Err(Error::Budget {
            name: name.into(),
            value: value.to_string(),
            message: format!(
                "needs about {}, more than {} ({RAISE})",
                format_bytes(bytes),
                self.describe()
            ),
        })
    }

    /// The limit and its source in words: "the 23.4 GiB available", "the 1.0 MiB of
    /// STARSPH_MAX_MEMORY", ….
    fn describe(&self) -> String {
        let size = format_bytes(self.limit as f64);
        match self.source {
            LimitSource::Explicit => format!("the limit of {size}"),
            LimitSource::Flag => format!("the {size} of --max-memory"),
            LimitSource::Environment => format!("the {size} of {ENV_VAR}"),
            LimitSource::Available => format!("the {size} available"),
            LimitSource::Fallback => format!("the default limit of {size}"),
        }
    }
}

/// Sets the process-wide limit to `bytes` (what `--max-memory` does); 0 removes it, so that the
/// environment variable or the available memory applies again.
pub fn set_process_limit(bytes: u64) {
    PROCESS_LIMIT.store(bytes, Ordering::Relaxed);
}

/// The bytes that `particles` particles are counted as needing: [`BYTES_PER_PARTICLE`] each.
pub fn particle_bytes(particles: f64) -> f64 {
    particles * BYTES_PER_PARTICLE as f64
}

/// Parses a size: a number of bytes, optionally with a fraction and a suffix K, M, G or T (powers
/// of 1024, any case, optionally followed by `B` or `iB`). The size must be at least 1 byte.
///
/// # Errors
/// A message saying what is wrong.
pub fn parse_bytes(text: &str) -> std::result::Result<u64, String> {
    let t = text.trim();
    let digits = t
        .find(|c: char| !(c.is_ascii_digit() || c == '.'))
        .unwrap_or(t.len());
    let (number, suffix) = t.split_at(digits);
    let suffix = suffix.trim();
    let unit: u64 = match suffix.to_ascii_uppercase().as_str() {
        "" | "B" => 1,
        "K" | "KB" | "KIB" => 1 << 10,
        "M" | "MB" | "MIB" => 1 << 20,
        "G" | "GB" | "GIB" => 1 << 30,
        "T" | "TB" | "TIB" => 1 << 40,
        _ => {
            return Err(format!(
                "unknown size suffix '{suffix}'; give bytes or a number with K, M, G or T"
            ))
        }
    };
    let value: f64 = number.parse().map_err(|_| {
        format!("'{number}' is not a number; give bytes or a number with K, M, G or T")
    })?;
    let bytes = value * unit as f64;
    if !(bytes >= 1.0 && bytes < u64::MAX as f64) {
        return Err("must be at least 1 byte and below 16 EiB".into());
    }
    Ok(bytes as u64)
}

/// A size in bytes for people: `512 B`, `1.5 KiB`, `23.4 GiB`, `1.8 TiB`, ….
pub fn format_bytes(bytes: f64) -> String {
    const UNITS: [&str; 7] = ["B", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB"];
    let mut v = bytes;
    let mut unit = 0;
    while v >= 1024.0 && unit + 1 < UNITS.len() {
        v /= 1024.0;
        unit += 1;
    }
    if unit == 0 {
        format!("{v:.0} B")
    } else {
        format!("{v:.1} {}", UNITS[unit])
    }
}

/// A particle count for people: exact below 10⁹, else in scientific notation.
fn format_count(n: f64) -> String {
    if n.is_finite() && n < 1e9 {
        format!("{}", n.round())
    } else {
        format!("{n:.2e}")
    }
}

/// `MemAvailable` of a `/proc/meminfo` text, in bytes.
fn mem_available(meminfo: &str) -> Option<u64> {
    let line = meminfo.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    kib.checked_mul(1024)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_parse_with_suffixes_and_bad_ones_are_refused() {
        for (text, bytes) in [
            ("1000", 1000),
            ("4K", 4096),
            ("512m", 512 << 20),
            ("1.5G", 3 << 29),
            ("2 GiB", 2 << 30),
            ("1T", 1 << 40),
            ("7B", 7),
        ] {
            assert_eq!(parse_bytes(text), Ok(bytes), "{text}");
        }
        for text in ["", "G", "12X", "-1G", "0", "1e30T", "lots"] {
            assert!(parse_bytes(text).is_err(), "{text}");
        }
        assert_eq!(format_bytes(512.0), "512 B");
        assert_eq!(format_bytes(1.5 * 1024.0 * 1024.0), "1.5 MiB");
        assert_eq!(
            mem_available("MemTotal: 100 kB\nMemAvailable:   2048 kB\n"),
            Some(2 << 20)
        );
        assert_eq!(mem_available("MemTotal: 100 kB\n"), None);
    }

    #[test]
    fn counts_over_the_limit_name_the_key_and_the_sizes() {
        let b = MemoryBudget::new(1 << 20);
        assert!(b.check_particles("initial.particles", &100, 100.0).is_ok());
        match b.check_particles("initial.particles", &1_000_000_000, 1e9) {
            Err(Error::Budget {
                name,
                value,
                message,
            }) => {
                assert_eq!(
                    (name.as_str(), value.as_str()),
                    ("initial.particles", "1000000000")
                );
                assert!(message.contains("1.9 TiB"), "{message}");
                assert!(message.contains("1.0 MiB"), "{message}");
                assert!(message.contains("STARSPH_MAX_MEMORY"), "{message}");
            }
            other => panic!("{other:?}"),
        }
        // A resolution: the message gives the count it makes.
        let e = b
            .check_particles("initial.resolution", &1000, 4e9)
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("initial.resolution = 1000 makes about 4.00e9 particles"),
            "{e}"
        );
        // Past what the tree can index, whatever the memory.
        let big = MemoryBudget::new(u64::MAX);
        let e = big
            .check_particles("particles", &1e12, 1e12)
            .unwrap_err()
            .to_string();
        assert!(e.contains("the tree can index"), "{e}");
        assert!(big
            .check_particles("particles", &f64::NAN, f64::NAN)
            .is_err());
        assert!(b.check_bytes("--bins", &10, 1e3).is_ok());
        assert!(
            matches!(b.check_bytes("--bins", &1e12, 1e14), Err(Error::Budget { name, .. }) if name == "--bins")
        );
    }
}
