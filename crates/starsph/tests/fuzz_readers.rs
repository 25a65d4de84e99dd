//! A mutation fuzzer of the file readers, on stable Rust: `.sph` snapshots ([`sph::read`]), text
//! particle tables ([`text::read`]), TOML parameter files ([`RunParameters::read`]), MESA profiles
//! ([`read_mesa`]) and text stellar profiles ([`read_table`]).
//!
//! Each target starts from valid seed inputs and applies random mutations (bit flips, byte
//! overwrites, truncations, insertions, deletions, duplicated chunks, splices of two seeds, numbers
//! replaced by huge ones, NaN, −0, `1e309` …; for `.sph`, fields overwritten with extreme integers
//! and floats and records duplicated or dropped). Each case is written to a temporary file and
//! read inside [`std::panic::catch_unwind`]. A case fails when the reader panics, when an error
//! message is longer than [`MAX_MESSAGE_CHARS`] characters (the messages quote inputs shortened),
//! or when a `.sph` file that reads is not written back to the same bytes.
//!
//! Before fuzzing, every file of the regression corpus `tests/data/fuzz/<target>/` is replayed.
//! A failing input is saved there (as `crash-<hash>`), so that it stays a regression test once
//! committed, and its path is printed.
//!
//! Environment: `STARSPH_FUZZ_SECONDS` — seconds of fuzzing per target (default 2; 0 replays the
//! corpus and the seeds only); `STARSPH_FUZZ_CASES` — at most this many mutated cases per target
//! (default: no limit); `STARSPH_FUZZ_SEED` — the seed of the random mutations (default fixed, so
//! that a run repeats: the cases are the same sequence on every machine, a faster one goes further
//! in the same time). CI bounds both, so that it replays a sequence that was explored before it
//! landed; a longer run (more seconds and cases, another seed) explores new inputs. For a long run
//! of every target:
//!
//! ```text
//! STARSPH_FUZZ_SECONDS=60 cargo test -p starsph --test fuzz_readers -- --test-threads=1 --nocapture
//! ```

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use starsph::io::sph::{self, Cooling, SphHeader, SphSnapshot};
use starsph::io::text;
use starsph::params::RunParameters;
use starsph::setup::star::{read_mesa, read_table, StellarProfile};
use starsph::{Error, Particles};

/// The longest error message (in characters, the file name included) a reader may give.
const MAX_MESSAGE_CHARS: usize = 600;

/// Deterministic pseudo-random numbers (splitmix64).
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in 0..n (0 when n = 0).
    fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            0
        } else {
            (self.next_u64() % n as u64) as usize
        }
    }

    fn pick<'a, T>(&mut self, items: &'a [T]) -> &'a T {
        &items[self.below(items.len())]
    }
}

/// What a reader is fed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Target {
    Sph,
    Text,
    Toml,
    Mesa,
    Profile,
}

impl Target {
    fn name(self) -> &'static str {
        match self {
            Target::Sph => "sph",
            Target::Text => "text",
            Target::Toml => "toml",
            Target::Mesa => "mesa",
            Target::Profile => "profile",
        }
    }

    fn file_name(self) -> &'static str {
        match self {
            Target::Sph => "case.sph",
            Target::Text => "case.txt",
            Target::Toml => "case.toml",
            Target::Mesa => "case.data",
            Target::Profile => "case.profile.txt",
        }
    }

    fn binary(self) -> bool {
        self == Target::Sph
    }
}

fn manifest_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn corpus_dir(target: Target) -> PathBuf {
    manifest_dir().join("tests/data/fuzz").join(target.name())
}

/// A small snapshot with distinct values (`cooling`: with the cooling columns).
fn snapshot(n: usize, cooling: bool) -> SphSnapshot {
    let mut p = Particles::new();
    for i in 0..n {
        let x = i as f64 + 0.5;
        p.position.push([x, -x, 2.0 * x]);
        p.velocity.push([0.1 * x, 0.2, -0.3]);
        p.acceleration.push([0.0, 1e-3 * x, 0.0]);
        p.mass.push(1.0 / (1.0 + x));
        p.smoothing_length.push(0.25 + x);
        p.density.push(3.0 * x);
        p.internal_energy.push(1.5);
        p.internal_energy_rate.push(-1e-9);
        p.potential.push(-2.0 / x);
        p.mean_molecular_weight.push(0.62);
        p.star.push(i as i32 % 2 + 1);
        p.velocity_divergence.push(1e-4);
        p.neighbour_count.push(0);
    }
    SphSnapshot {
        header: SphHeader {
            nnopt: 48,
            t: 1.25,
            nout: 3,
            ..SphHeader::default()
        },
        cooling: cooling.then(|| Cooling {
            ueq: (0..n).map(|i| i as f64).collect(),
            tthermal: vec![1e3; n],
        }),
        particles: p,
    }
}

/// The valid inputs each target starts from.
fn seeds(target: Target, scratch: &Path) -> Vec<Vec<u8>> {
    match target {
        Target::Sph => [(3, false), (2, true), (0, false), (1, false)]
            .into_iter()
            .map(|(n, cooling)| {
                let path = scratch.join("seed.sph");
                sph::write(&path, &snapshot(n, cooling)).unwrap();
                std::fs::read(&path).unwrap()
            })
            .collect(),
        Target::Text => {
            let path = scratch.join("seed.txt");
            text::write_density_table(&path, &snapshot(4, false).particles).unwrap();
            vec![
                std::fs::read(&path).unwrap(),
                b"# x y z m h rho\n0 0 0 1 0.5 1\n1 0.5 0.25 2 0.5 1e-3\n".to_vec(),
                b"# m,z,y,x,vx,vy,vz,u\n1,2,3,4,0,0,0,1.5D+00\n2 , 1, 0, -1, 1, 1, 1, 0\n".to_vec(),
                b"\xEF\xBB\xBF# x y z m # units: cgs\r\n1 2 3 4\r\n\r\n5 6 7 8 # last\r\n".to_vec(),
            ]
        }
        Target::Toml => {
            let mut out = Vec::new();
            for name in [
                "sod",
                "sedov",
                "evrard",
                "noh",
                "gresho",
                "collision",
                "relax",
            ] {
                let path = manifest_dir().join(format!("../../examples/{name}/{name}.toml"));
                if let Ok(bytes) = std::fs::read(&path) {
                    out.push(bytes);
                }
            }
            assert!(!out.is_empty(), "no example parameter files found");
            out
        }
        Target::Mesa => {
            let full = std::fs::read_to_string(manifest_dir().join("tests/data/polytrope_n3.data"))
                .unwrap();
            // The fixture as shipped, and a short version (header and 12 rows), which mutations
            // explore faster.
            let short: Vec<&str> = full.lines().take(18).collect();
            vec![
                full.clone().into_bytes(),
                (short.join("\n") + "\n").into_bytes(),
            ]
        }
        Target::Profile => {
            let path = scratch.join("seed.profile.txt");
            StellarProfile::polytrope(1.5, 1.0, 1.0)
                .unwrap()
                .write_table(&path)
                .unwrap();
            let written = std::fs::read(&path).unwrap();
            let short: Vec<&[u8]> = written.split(|&b| b == b'\n').take(12).collect();
            vec![
                short.join(&b'\n'),
                b"# r rho P m\n0 1 1 0\n0.5 0.5 0.3 0.3\n1 0 0 0.5\n".to_vec(),
                b"# radius, density, internal_energy\n0, 2, 1\n0.5, 1, 0.5\n1, 0, 0\n".to_vec(),
            ]
        }
    }
}

/// Replacements for a number in a text input.
const NUMBERS: [&str; 24] = [
    "1e309",
    "-1e309",
    "NaN",
    "nan",
    "-nan",
    "inf",
    "-inf",
    "-0",
    "0",
    "-0.0",
    "1e-320",
    "4.9406564584124654e-324",
    "1.7976931348623157e308",
    "99999999999999999999999999999",
    "-1",
    "2147483647",
    "-2147483648",
    "4294967296",
    "18446744073709551616",
    "1D+400",
    "0x10",
    "1.5e",
    "",
    "1e99999999999",
];

/// Bytes that change how text is split.
const SPECIAL_BYTES: [u8; 14] = [
    b'\n', b'\r', b',', b'#', b' ', b'\t', b'=', b'[', b']', b'"', 0, 0xFF, 0xEF, b'.',
];

/// Overwrites an aligned 4- or 8-byte field of a binary input with an extreme value.
fn overwrite_field(rng: &mut Rng, b: &mut [u8]) {
    if b.len() < 8 {
        return;
    }
    if rng.below(2) == 0 {
        let values: [i32; 11] = [
            0,
            -1,
            1,
            i32::MAX,
            i32::MIN,
            4,
            140,
            156,
            164,
            (140i32).swap_bytes(),
            1 << 20,
        ];
        let at = rng.below(b.len() / 4) * 4;
        let v = rng.pick(&values).to_le_bytes();
        let end = (at + 4).min(b.len());
        b[at..end].copy_from_slice(&v[..end - at]);
    } else {
        let values: [f64; 9] = [
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            -0.0,
            0.0,
            f64::MAX,
            f64::MIN_POSITIVE / 2.0,
            -1.0,
            1e300,
        ];
        let at = rng.below(b.len() - 7);
        b[at..at + 8].copy_from_slice(&rng.pick(&values).to_le_bytes());
    }
}

/// Replaces a number (a run of digits, signs, `.` and exponent letters that holds a digit) of a
/// text input.
fn replace_number(rng: &mut Rng, b: &mut Vec<u8>) {
    let is_num = |c: u8| c.is_ascii_digit() || matches!(c, b'.' | b'-' | b'+' | b'e' | b'E');
    let starts: Vec<usize> = (0..b.len())
        .filter(|&k| b[k].is_ascii_digit() && (k == 0 || !is_num(b[k - 1])))
        .collect();
    if starts.is_empty() {
        return;
    }
    let start = *rng.pick(&starts);
    let mut end = start;
    while end < b.len() && is_num(b[end]) {
        end += 1;
    }
    let with = rng.pick(&NUMBERS).as_bytes().to_vec();
    b.splice(start..end, with);
}

/// One random mutation of `b`; `others` are the seeds to splice with.
fn mutate_once(rng: &mut Rng, target: Target, b: &mut Vec<u8>, others: &[Vec<u8>]) {
    let len = b.len();
    match rng.below(11) {
        0 => {
            if len > 0 {
                let at = rng.below(len);
                b[at] ^= 1 << rng.below(8);
            }
        }
        1 => {
            if len > 0 {
                let at = rng.below(len);
                b[at] = if rng.below(2) == 0 {
                    *rng.pick(&SPECIAL_BYTES)
                } else {
                    rng.next_u64() as u8
                };
            }
        }
        2 => b.truncate(rng.below(len + 1)),
        3 => {
            let at = rng.below(len + 1);
            let n = 1 + rng.below(16);
            let bytes: Vec<u8> = (0..n)
                .map(|_| {
                    if rng.below(2) == 0 {
                        *rng.pick(&SPECIAL_BYTES)
                    } else {
                        rng.next_u64() as u8
                    }
                })
                .collect();
            b.splice(at..at, bytes);
        }
        4 => {
            // Duplicate a chunk (a line, a record, a section) somewhere.
            if len > 0 {
                let start = rng.below(len);
                let end = (start + 1 + rng.below(256)).min(len);
                let chunk = b[start..end].to_vec();
                let at = rng.below(len + 1);
                b.splice(at..at, chunk);
            }
        }
        5 => {
            if len > 0 {
                let start = rng.below(len);
                let end = (start + 1 + rng.below(64)).min(len);
                b.drain(start..end);
            }
        }
        6 => {
            // Splice: the start of this input and the end of another.
            let other = rng.pick(others);
            let cut = rng.below(len + 1);
            let from = rng.below(other.len() + 1);
            b.truncate(cut);
            b.extend_from_slice(&other[from..]);
        }
        7 | 8 => {
            if target.binary() {
                overwrite_field(rng, b);
            } else {
                replace_number(rng, b);
            }
        }
        9 => {
            if target.binary() {
                // Duplicate or drop whole particle records (148 bytes with markers).
                let rec = 148;
                if len >= 172 + rec {
                    let records = (len - 172) / rec;
                    let at = 172 + rng.below(records) * rec;
                    if rng.below(2) == 0 {
                        let chunk = b[at..at + rec].to_vec();
                        b.splice(at..at, chunk);
                    } else {
                        b.drain(at..at + rec);
                    }
                }
            } else {
                // Line endings: all LF to CRLF or to CR, or a BOM in front.
                match rng.below(3) {
                    0 => {
                        *b = b
                            .iter()
                            .flat_map(|&c| {
                                if c == b'\n' {
                                    vec![b'\r', b'\n']
                                } else {
                                    vec![c]
                                }
                            })
                            .collect()
                    }
                    1 => b
                        .iter_mut()
                        .filter(|c| **c == b'\n')
                        .for_each(|c| *c = b'\r'),
                    _ => {
                        b.splice(0..0, *b"\xEF\xBB\xBF");
                    }
                }
            }
        }
        _ => {
            // Repeat a short chunk many times (long lines, many columns, many records).
            if len > 0 {
                let start = rng.below(len);
                let end = (start + 1 + rng.below(8)).min(len);
                let chunk = b[start..end].to_vec();
                let times = 1 + rng.below(5000);
                let at = rng.below(len + 1);
                b.splice(
                    at..at,
                    chunk.iter().copied().cycle().take(chunk.len() * times),
                );
            }
        }
    }
}

/// The length of an error message in characters.
fn message_chars(e: &Error) -> usize {
    e.to_string().chars().count()
}

/// Reads `path` with the target's reader; `Err` describes a failure of the property.
fn check(target: Target, path: &Path, scratch: &Path) -> Result<(), String> {
    let bounded = |e: Error| -> Result<(), String> {
        // TOML syntax messages come from the toml crate; only the crate's own are bounded.
        if target != Target::Toml && message_chars(&e) > MAX_MESSAGE_CHARS {
            Err(format!(
                "error message of {} characters: {}",
                message_chars(&e),
                e.to_string().chars().take(300).collect::<String>()
            ))
        } else {
            Ok(())
        }
    };
    match target {
        Target::Sph => match sph::read(path) {
            Ok(snap) => {
                // What reads writes back to the same bytes (ncooling normalised to 0 or 1).
                let back = scratch.join("back.sph");
                sph::write(&back, &snap).map_err(|e| format!("write back: {e}"))?;
                let original = std::fs::read(path).unwrap();
                let written = std::fs::read(&back).unwrap();
                let mut expected = original.clone();
                if expected.len() >= 4 + 128 {
                    let ncooling = i32::from(snap.cooling.is_some());
                    expected[4 + 124..4 + 128].copy_from_slice(&ncooling.to_le_bytes());
                }
                if written != expected {
                    return Err("a snapshot that reads does not write back the same".into());
                }
                Ok(())
            }
            Err(e) => bounded(e),
        },
        Target::Text => match text::read(path) {
            Ok(t) => {
                if t.lines.len() != t.particles.len() || t.particles.check_lengths().is_err() {
                    return Err("particle columns and line numbers disagree".into());
                }
                Ok(())
            }
            Err(e) => bounded(e),
        },
        Target::Toml => RunParameters::read(path).map(|_| ()).or_else(bounded),
        Target::Mesa => read_mesa(path).map(|_| ()).or_else(bounded),
        Target::Profile => read_table(path, 5.0 / 3.0).map(|_| ()).or_else(bounded),
    }
}

/// A short hash of an input, for its corpus file name (FNV-1a).
fn hash(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// Runs one case; a failure is described and, unless the input came from the corpus (`from` is
/// its path), saved there.
fn run_case(target: Target, input: &[u8], scratch: &Path, from: &str) -> Option<String> {
    let path = scratch.join(target.file_name());
    std::fs::write(&path, input).unwrap();
    let outcome = catch_unwind(AssertUnwindSafe(|| check(target, &path, scratch)));
    let failure = match outcome {
        Ok(Ok(())) => return None,
        Ok(Err(what)) => what,
        Err(panic) => {
            let text = panic
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default();
            format!("panic: {text}")
        }
    };
    let dir = corpus_dir(target);
    if Path::new(from).starts_with(&dir) {
        return Some(format!("{} ({from}): {failure}", target.name()));
    }
    std::fs::create_dir_all(&dir).unwrap();
    let saved = dir.join(format!("crash-{:016x}", hash(input)));
    std::fs::write(&saved, input).unwrap();
    Some(format!(
        "{} ({from}): {failure}; input saved as {}",
        target.name(),
        saved.display()
    ))
}

fn fuzz_seconds() -> f64 {
    std::env::var("STARSPH_FUZZ_SECONDS")
        .ok()
        .and_then(|s| s.parse::<f64>().ok())
        .filter(|s| s.is_finite() && *s >= 0.0)
        .unwrap_or(2.0)
}

fn fuzz_cases() -> u64 {
    std::env::var("STARSPH_FUZZ_CASES")
        .ok()
        .and_then(|s| s.parse::<u64>().ok())
        .unwrap_or(u64::MAX)
}

fn fuzz_seed() -> u64 {
    std::env::var("STARSPH_FUZZ_SEED")
        .ok()
        .and_then(|s| s.parse::<u64>().ok())
        .unwrap_or(0x005E_ED0F_57A5)
}

/// Replays the corpus and the seeds of `target`, then fuzzes it for [`fuzz_seconds`]; panics
/// listing every failure.
fn fuzz(target: Target) {
    let scratch = std::env::temp_dir().join(format!(
        "starsph-fuzz-{}-{}",
        std::process::id(),
        target.name()
    ));
    let _ = std::fs::remove_dir_all(&scratch);
    std::fs::create_dir_all(&scratch).unwrap();
    let mut failures = Vec::new();

    // The regression corpus first.
    let mut corpus: Vec<PathBuf> = std::fs::read_dir(corpus_dir(target))
        .map(|entries| entries.filter_map(|e| e.ok().map(|e| e.path())).collect())
        .unwrap_or_default();
    corpus.sort();
    for path in &corpus {
        let input = std::fs::read(path).unwrap();
        failures.extend(run_case(
            target,
            &input,
            &scratch,
            &path.display().to_string(),
        ));
    }
    let seeds = seeds(target, &scratch);
    for (k, seed) in seeds.iter().enumerate() {
        failures.extend(run_case(target, seed, &scratch, &format!("seed {k}")));
    }

    let seed = fuzz_seed() ^ hash(target.name().as_bytes());
    let mut rng = Rng(seed);
    let budget = Duration::from_secs_f64(fuzz_seconds());
    let start = Instant::now();
    let mut cases = 0u64;
    let max_cases = fuzz_cases();
    while start.elapsed() < budget && cases < max_cases && failures.len() < 10 {
        let mut input = rng.pick(&seeds).clone();
        for _ in 0..1 + rng.below(4) {
            mutate_once(&mut rng, target, &mut input, &seeds);
        }
        cases += 1;
        failures.extend(run_case(target, &input, &scratch, &format!("case {cases}")));
    }
    let _ = std::fs::remove_dir_all(&scratch);
    eprintln!(
        "fuzz {}: {} corpus files, {} seeds, {cases} mutated cases in {:.1} s (seed {seed})",
        target.name(),
        corpus.len(),
        seeds.len(),
        start.elapsed().as_secs_f64()
    );
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn fuzz_sph() {
    fuzz(Target::Sph);
}

#[test]
fn fuzz_text_table() {
    fuzz(Target::Text);
}

#[test]
fn fuzz_parameter_file() {
    fuzz(Target::Toml);
}

#[test]
fn fuzz_mesa_profile() {
    fuzz(Target::Mesa);
}

#[test]
fn fuzz_text_profile() {
    fuzz(Target::Profile);
}
